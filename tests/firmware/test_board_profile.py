"""The board kit's first power-on profile (config/board/first_power_on.toml), checked
against the front end by controller_c/firmware/tools/board_profile.py: the shipped one is
accepted and rendered as the firmware's boot limits; an inconsistent one is refused with
one line naming the file, the key and the value (exit 2), and stops the firmware build."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "controller_c" / "firmware" / "tools" / "board_profile.py"
PROFILE = ROOT / "config" / "board" / "first_power_on.toml"


def run(profile: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), str(profile), *extra],
                          capture_output=True, text=True, timeout=60)


def edited(tmp_path: Path, key: str, value: str) -> Path:
    text = PROFILE.read_text()
    new, n = re.subn(rf"(?m)^{key}\s*=\s*[^#\n]*", f"{key} = {value} ", text)
    assert n == 1, key
    p = tmp_path / "profile.toml"
    p.write_text(new)
    return p


def test_shipped_profile_accepted_and_rendered(tmp_path) -> None:
    res = run(PROFILE, "--header", str(tmp_path / "profile_gen.h"))
    assert res.returncode == 0, res.stderr
    h = (tmp_path / "profile_gen.h").read_text()
    assert "#define PZ_PROFILE_VOLTAGE_LIMIT 5.0f" in h
    assert "#define PZ_PROFILE_SLEW_V_PER_S 1000.0f" in h
    assert "#define PZ_PROFILE_CURRENT_LIMIT 2e-05f" in h
    assert "#define PZ_PROFILE_WATCHDOG_MS 5u" in h


@pytest.mark.parametrize(("key", "value", "words"), [
    ("voltage_limit_v", "50.0", "first power-on limit is in"),
    ("voltage_limit_v", "0.001", "16 DAC LSBs"),
    ("slew_v_per_s", "1.0", "below one DAC LSB"),
    ("slew_v_per_s", "1e6", "faster than the amplifier"),
    ("current_limit_a", "200e-6", "inside the current channel's range"),
    ("watchdog_ms", "0", "WATCHDOG_MS"),
    ("tip_full_scale_m", "50e-6", "the firmware's full scale is 2.56e-05"),
    ("charge_gain_v_per_c", "1e6", "not the ADC's 10 V range"),
    ("amp_gain", "10.0", "DAC full scale is +-80 V"),
    ("adc_bits", "12", "16 bits"),
    ("adc_range_v", "2.5", "+-5 V and +-10 V"),
    ("rate_hz", "100000.0", "period budget"),
    ("voltage_limit_v", '"low"', "a finite number is needed"),
])
def test_inconsistent_profile_refused_in_one_line(tmp_path, key, value, words) -> None:
    p = edited(tmp_path, key, value)
    res = run(p, "--header", str(tmp_path / "h.h"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert lines[0].startswith(f"board_profile: error: {p}: [") and f"{key} = " in lines[0]
    assert words in lines[0]
    assert not (tmp_path / "h.h").exists()


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="no ARM toolchain")
def test_refused_profile_stops_the_board_build(tmp_path) -> None:
    p = edited(tmp_path, "voltage_limit_v", "50.0")
    res = subprocess.run(
        ["make", "-C", str(ROOT / "controller_c" / "firmware"), "BOARD=stm32f407",
         "FRONTEND=spi", f"PROFILE={p}", f"BUILD={tmp_path / 'build'}",
         f"PYTHON={sys.executable}", str(tmp_path / "build" / "piezoctl_daq.elf")],
        capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert f"board_profile: error: {p}: [first_power_on] voltage_limit_v = 50.0" in res.stderr
    assert not (tmp_path / "build" / "piezoctl_daq.elf").exists()
