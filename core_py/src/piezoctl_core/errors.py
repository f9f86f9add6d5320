"""The one exception base of piezoctl: every user-facing error derives from
:class:`PiezoctlError` (the host re-exports it as :class:`piezoctl.errors.PiezoctlError`)."""

from __future__ import annotations

__all__ = ["PiezoctlError"]


class PiezoctlError(Exception):
    """Base of every error piezoctl reports to its user (invalid configuration, protocol
    violation, dead link, refused device or target); catch it to handle them all.

    The subclasses also derive from the builtin that fits (``ValueError`` for invalid
    input, ``RuntimeError`` for a failing link), so existing ``except ValueError`` code keeps
    working.
    """
