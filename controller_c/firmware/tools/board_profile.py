#!/usr/bin/env python3
"""Check a board's first power-on profile against its front end; render it for the build.

``config/board/first_power_on.toml`` (docs/board.md) states the front end (ADC range and
bits, the analog conditioning of each channel, the DAC and the HV amplifier) and the
first power-on limits (a low voltage limit, a slew and a current limit, the watchdog).
This tool refuses, with one line naming the file, the key and the value, a profile whose
front end is not the firmware's (board/frontend.h full scales, the SPI build's 16-bit ADC
and 18-bit DAC, +-80 V at the amplifier) or whose limits the front end cannot honour
(beyond its range, finer than its resolution, faster than the amplifier), and writes
``profile_gen.h`` for the firmware (``--header``). Exit 0 ok, 2 refused. Usage:

    board_profile.py PROFILE [--frontend-h board/frontend.h] [--header OUT.h]
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import tomllib
from pathlib import Path

FW = Path(__file__).resolve().parents[1]
#: The first power-on ceiling of VOLTAGE_LIMIT [V] (docs/board.md).
FIRST_VOLTAGE_MAX = 20.0
#: The DAC full scale at the amplifier output [V] (frontend.h: +-80 V).
AMP_FULL_SCALE = 80.0
#: The SPI build's converters (Makefile FRONTEND=spi).
ADC_BITS, DAC_BITS = 16, 18
#: The fastest rate the SPI front end's period budget allows [Hz] (11 us, docs/board.md).
RATE_MAX = 84e6 / 924


class ProfileError(ValueError):
    """The profile is refused; the message is the one line."""


def firmware_full_scales(frontend_h: Path) -> dict[str, float]:
    """FE_TIP_FS, FE_CHARGE_FS, FE_CURRENT_FS of board/frontend.h."""
    text = frontend_h.read_text()
    out = {}
    for name in ("TIP", "CHARGE", "CURRENT"):
        m = re.search(rf"#define FE_{name}_FS ([0-9.eE+-]+)f", text)
        if not m:
            raise ProfileError(f"{frontend_h}: no FE_{name}_FS")
        out[name.lower()] = float(m.group(1))
    return out


def check(path: Path, frontend_h: Path) -> dict[str, float]:
    """The checked profile's values (raises :class:`ProfileError` with one line)."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProfileError(f"{path}: {exc}") from None

    def num(table: str, key: str) -> float:
        v = data.get(table, {}).get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ProfileError(f"{path}: [{table}] {key} = {v!r}: a finite number is needed")
        return float(v)

    def refuse(table: str, key: str, why: str) -> None:
        raise ProfileError(f"{path}: [{table}] {key} = {data[table][key]!r}: {why}")

    fe, lim = "front_end", "first_power_on"
    if int(num(fe, "adc_bits")) != ADC_BITS:
        refuse(fe, "adc_bits", f"the SPI front end's ADC has {ADC_BITS} bits (AD7606-class)")
    if int(num(fe, "dac_bits")) != DAC_BITS:
        refuse(fe, "dac_bits", f"the SPI front end's DAC has {DAC_BITS} bits (AD5781-class)")
    rng = num(fe, "adc_range_v")
    if rng not in (5.0, 10.0):
        refuse(fe, "adc_range_v", "the AD7606 ranges are +-5 V and +-10 V")
    fw = firmware_full_scales(frontend_h)
    for ch, unit, gain in (("tip", "m", "sensor_gain_v_per_m"),
                           ("charge", "c", "charge_gain_v_per_c"),
                           ("current", "a", "current_gain_v_per_a")):
        key = f"{ch}_full_scale_{unit}"
        fs = num(fe, key)
        if abs(fs - fw[ch]) > 1e-6 * fw[ch]:
            refuse(fe, key, f"the firmware's full scale is {fw[ch]:g} ({frontend_h.name} "
                   f"FE_{ch.upper()}_FS)")
        if abs(num(fe, gain) * fs - rng) > 1e-3 * rng:
            refuse(fe, gain, f"maps the full scale {fs:g} to {num(fe, gain) * fs:g} V, not "
                   f"the ADC's {rng:g} V range")
    if abs(num(fe, "dac_vref_v") * num(fe, "amp_gain") - AMP_FULL_SCALE) > 1e-6:
        refuse(fe, "amp_gain", f"dac_vref_v x amp_gain = "
               f"{num(fe, 'dac_vref_v') * num(fe, 'amp_gain'):g} V, the firmware's DAC full "
               f"scale is +-{AMP_FULL_SCALE:g} V")
    rate = num(fe, "rate_hz")
    if not 0 < rate <= RATE_MAX:
        refuse(fe, "rate_hz", f"the SPI front end's period budget allows up to "
               f"{RATE_MAX:.0f} Hz")
    dac_lsb = AMP_FULL_SCALE / 2 ** (DAC_BITS - 1)
    u = num(lim, "voltage_limit_v")
    if not 16 * dac_lsb <= u <= FIRST_VOLTAGE_MAX:
        refuse(lim, "voltage_limit_v", f"a first power-on limit is in [{16 * dac_lsb:.4g}, "
               f"{FIRST_VOLTAGE_MAX:g}] V (16 DAC LSBs .. the first power-on ceiling)")
    slew = num(lim, "slew_v_per_s")
    if slew / rate < dac_lsb:
        refuse(lim, "slew_v_per_s", f"{slew / rate:.3g} V per period is below one DAC LSB "
               f"({dac_lsb:.3g} V): the output could never move")
    if slew > num(fe, "amp_slew_v_per_s"):
        refuse(lim, "slew_v_per_s", f"faster than the amplifier's "
               f"{num(fe, 'amp_slew_v_per_s'):g} V/s")
    i_lim = num(lim, "current_limit_a")
    i_lsb = fw["current"] / 2 ** (ADC_BITS - 1)
    if not 16 * i_lsb <= i_lim < fw["current"]:
        refuse(lim, "current_limit_a", f"must be in [{16 * i_lsb:.3g}, {fw['current']:g}) A "
               "(16 ADC LSBs .. inside the current channel's range)")
    wd = num(lim, "watchdog_ms")
    if not (1 <= wd <= 1000 and wd == int(wd)):
        refuse(lim, "watchdog_ms", "WATCHDOG_MS is a whole number of ms in 1..1000")
    return {"voltage_limit_v": u, "slew_v_per_s": slew, "current_limit_a": i_lim,
            "watchdog_ms": wd, "rate_hz": rate}


def header(values: dict[str, float], source: Path) -> str:
    """profile_gen.h: the checked limits as the firmware's boot values."""
    return (f"/* Generated by tools/board_profile.py from {source.name}: do not edit. */\n"
            "#ifndef PZ_PROFILE_GEN_H\n#define PZ_PROFILE_GEN_H\n"
            f"#define PZ_PROFILE_VOLTAGE_LIMIT {values['voltage_limit_v']!r}f\n"
            f"#define PZ_PROFILE_SLEW_V_PER_S {values['slew_v_per_s']!r}f\n"
            f"#define PZ_PROFILE_CURRENT_LIMIT {values['current_limit_a']!r}f\n"
            f"#define PZ_PROFILE_WATCHDOG_MS {int(values['watchdog_ms'])}u\n"
            "#endif\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile")
    ap.add_argument("--frontend-h", default=str(FW / "board" / "frontend.h"))
    ap.add_argument("--header", default=None, help="write profile_gen.h here")
    a = ap.parse_args(argv)
    try:
        values = check(Path(a.profile), Path(a.frontend_h))
    except ProfileError as exc:
        print(f"board_profile: error: {exc}", file=sys.stderr)
        return 2
    if a.header:
        text = header(values, Path(a.profile))
        out = Path(a.header)
        if not out.exists() or out.read_text() != text:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(text)
    print(f"board_profile: {a.profile}: ok (VOLTAGE_LIMIT {values['voltage_limit_v']:g} V, "
          f"slew {values['slew_v_per_s']:g} V/s, current limit "
          f"{values['current_limit_a'] * 1e6:g} uA, WATCHDOG_MS {int(values['watchdog_ms'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
