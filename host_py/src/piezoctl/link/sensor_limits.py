"""The host loops' sensor plausibility limits and device-fault bits, one place for both
loops: the Python loop (:mod:`piezoctl.engines.runner`) checks each measurement against them, the C
loop (:mod:`piezoctl.engines.rtloop`) is configured with them, and the verdict reads them. The CAN
signal ranges of the protocol are wider.
"""

from __future__ import annotations

from piezoctl_core.experiment import TIP_RANGE_M

__all__ = ["CHARGE_RANGE_C", "CURRENT_RANGE_A", "DEVICE_FAULT_BITS", "TIP_RANGE_M"]

#: |tip| [m] (the same limit the experiment's reference is checked against)
TIP_RANGE_M = TIP_RANGE_M
#: |charge| [C]
CHARGE_RANGE_C = 1e-4
#: |current| [A]
CURRENT_RANGE_A = 1.6e-2
#: status bits that stop a run as a device fault: PZ_STATUS_WATCHDOG, PZ_STATUS_SENSOR_RANGE
DEVICE_FAULT_BITS = 0x1000 | 0x8000
