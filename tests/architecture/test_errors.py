"""Every exception class piezoctl defines derives from the one base, piezoctl.errors."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import piezoctl
import piezoctl_core
import piezoctl_emulator
from piezoctl.errors import PiezoctlError

#: control flow inside the host loop, never shown to a user; SIGTERM / SIGHUP raised as a
#: KeyboardInterrupt (a BaseException: no ``except Exception`` may swallow the stop)
NOT_USER_FACING = {"piezoctl.engines.host_loop.Stop", "piezoctl.signals.StopSignal",
                   "piezoctl.engines.target.StopRequest"}  # a stop, as KeyboardInterrupt


def _exception_classes():
    for pkg in (piezoctl_core, piezoctl_emulator, piezoctl):
        for mod in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if mod.name.endswith("__main__"):
                continue
            m = importlib.import_module(mod.name)
            for _, obj in inspect.getmembers(m, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__ == m.__name__:
                    yield f"{m.__name__}.{obj.__name__}", obj


def test_every_error_derives_from_the_base():
    found = dict(_exception_classes())
    assert "piezoctl_core.schema.ConfigError" in found and "piezoctl.link.transport_base.LinkError" in found
    bad = [name for name, cls in found.items()
           if name not in NOT_USER_FACING and not issubclass(cls, PiezoctlError)]
    assert not bad, bad


def test_errors_keep_their_builtin_bases():
    from piezoctl.errors import ConfigError, ProtocolError
    from piezoctl.link.transport import LinkError

    assert issubclass(ConfigError, ValueError) and issubclass(ProtocolError, ValueError)
    assert issubclass(LinkError, RuntimeError)
