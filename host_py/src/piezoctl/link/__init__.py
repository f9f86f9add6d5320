"""The link to a bench (the ``link/`` room of the architecture).

:mod:`~piezoctl.link.transport` (serial, inproc, ``open_transport``) on
:mod:`~piezoctl.link.transport_base`, :mod:`~piezoctl.link.can_transport` (CAN, python-can
loaded only when used), :mod:`~piezoctl.link.devices` (the bench's devices behind a
transport), :mod:`~piezoctl.link.sensor_limits` (the ranges of the front end) and
:mod:`~piezoctl.link.bench_check` (the bench's own checks before a run). See
docs/architecture.md.
"""
