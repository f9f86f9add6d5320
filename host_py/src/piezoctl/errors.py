"""Errors of piezoctl: one base, :class:`PiezoctlError`, that every user-facing error
derives from.

=====================================  ==========================================
:class:`PiezoctlError`                 the base (defined in :mod:`piezoctl_core.errors`)
:class:`~piezoctl_core.config.ConfigError`   an invalid configuration file or field (``ValueError``)
:class:`~piezoctl_core.protocol.ProtocolError`  a protocol definition or payload error (``ValueError``)
:class:`piezoctl.link.transport.LinkError`  a dead, silent or broken link (``RuntimeError``)
:class:`piezoctl.link.devices.DeviceError`  a device refused or faulted (``RuntimeError``)
:class:`piezoctl.engines.remote.RemoteError`   the firmware refused a request (``ValueError``)
:class:`piezoctl.engines.rtloop.CLoopUnavailable`  the C real-time loop cannot run here (``ValueError``)
:class:`piezoctl.link.bench_check.BenchMismatch`  the bench does not fit the run (``ValueError``)
=====================================  ==========================================

Example
-------
>>> from piezoctl.errors import PiezoctlError
>>> from piezoctl_core.experiment import Experiment
>>> try:
...     Experiment.load("no_such_experiment")
... except (PiezoctlError, FileNotFoundError) as exc:
...     print(type(exc).__name__)
FileNotFoundError
"""

from __future__ import annotations

from piezoctl_core.config import ConfigError
from piezoctl_core.errors import PiezoctlError
from piezoctl_core.protocol import ProtocolError

__all__ = ["ConfigError", "PiezoctlError", "ProtocolError"]
