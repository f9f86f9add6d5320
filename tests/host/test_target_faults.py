"""A target fault in words (issue 18.6): every code of the protocol's errors table has a
line of words, never the raw dict; the servo's own faults name the channel and its range
from the target's limits, and map to the exit codes of the README's table."""

from __future__ import annotations

import pytest
from piezoctl.engines.target import describe_fault, fault_exit_code
from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK, EXIT_SENSOR
from piezoctl_core.protocol import load_protocol

MID = 32768  # 16-bit front end: the default limits are (mid - 1.5) LSB
INFO = {"limit_tip": (MID - 1.5) * 25.6e-6 / MID, "limit_charge": (MID - 1.5) * 10.24e-6 / MID,
        "limit_current": (MID - 1.5) * 102.4e-6 / MID, "fe_watchdog_periods": 3.0,
        "host_timeout_ms": 20.0}


@pytest.mark.parametrize("err", load_protocol().errors, ids=lambda e: e.name)
def test_every_protocol_fault_code_has_words(err):
    line = describe_fault({"code": err.code, "status": 0, "detail": 1}, INFO, 7)
    assert line.endswith(" at sample 7") and "\n" not in line
    assert "{" not in line and "'code'" not in line
    assert fault_exit_code(err.code) in (EXIT_SENSOR, EXIT_LINK, EXIT_DEVICE)


@pytest.mark.parametrize(("fault", "words", "code"), [
    ({"code": 6, "detail": 4}, "current channel out of range (\u00b1102.4 \u00b5A)", EXIT_SENSOR),
    ({"code": 6, "detail": 1}, "tip channel out of range (\u00b125.6 \u00b5m)", EXIT_SENSOR),
    ({"code": 6, "detail": 2 | 16}, "charge channel invalid (NaN: a failed conversion)",
     EXIT_SENSOR),
    ({"code": 6, "detail": 5}, "tip channel out of range (\u00b125.6 \u00b5m) and current "
                               "channel out of range (\u00b1102.4 \u00b5A)", EXIT_SENSOR),
    ({"code": 5, "detail": 3}, "front end silent: no completed conversion for 3 sample "
                               "periods (FE_WATCHDOG_PERIODS 3), output at 0 V", EXIT_SENSOR),
    ({"code": 7, "detail": 200}, "host link silent for 20 ms (HOST_POLICY 1): the target "
                                 "ramped to 0 V", EXIT_LINK),
    ({"code": 12, "detail": 0x5}, "controller fault, status 0x0005 (FAULT_INPUT, "
                                  "FAULT_STATE)", EXIT_DEVICE),
])
def test_servo_faults_in_words(fault, words, code):
    assert describe_fault(fault, INFO, 1002) == f"{words} at sample 1002"
    assert fault_exit_code(fault["code"]) == code
