"""Filters in the loop (issue 22, point 3): the design of biquad sections (notch,
low-pass, lead-lag) and the C chain ``controller_c/src/pz_filter.c`` behind a thin class.

Every section is designed in continuous time and mapped with the bilinear transform,
prewarped at its characteristic frequency (so a notch sits exactly at ``f0``), into the
normalized form ``(b0, b1, b2, a1, a2)`` of ``pz_biquad_t`` (``a0 = 1``). The C chain runs
them in transposed direct form II, in ``pz_real`` (float32 on the MCU).
:func:`notches_from_frf` places notches on the resonances of a measured ``frf.csv``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FILTER_SCHEMA",
    "BiquadChain",
    "Section",
    "chain_response",
    "leadlag",
    "lowpass",
    "notch",
    "notches_from_frf",
    "read_filter",
    "render_filter_table",
]

#: A normalized section ``(b0, b1, b2, a1, a2)``.
Section = tuple[float, float, float, float, float]

#: Most sections of one chain (PZ_FILTER_MAX_SECTIONS).
MAX_SECTIONS = 8


def _bilinear(num: Sequence[float], den: Sequence[float], fs: float, f_warp: float) -> Section:
    """``(n2 s^2 + n1 s + n0) / (d2 s^2 + d1 s + d0)`` -> z, with ``s = c (1 - z^-1) /
    (1 + z^-1)``, ``c = 2 pi f_warp / tan(pi f_warp / fs)``."""
    n2, n1, n0 = num
    d2, d1, d0 = den
    c = 2.0 * math.pi * f_warp / math.tan(math.pi * f_warp / fs)
    cc = c * c
    if n2 == 0.0 and d2 == 0.0:  # first order: no (1 + z^-1) factor on both sides
        b1o = (n1 * c + n0, n0 - n1 * c)
        a1o = (d1 * c + d0, d0 - d1 * c)
        return (b1o[0] / a1o[0], b1o[1] / a1o[0], 0.0, a1o[1] / a1o[0], 0.0)
    b = (n2 * cc + n1 * c + n0, 2.0 * (n0 - n2 * cc), n2 * cc - n1 * c + n0)
    a = (d2 * cc + d1 * c + d0, 2.0 * (d0 - d2 * cc), d2 * cc - d1 * c + d0)
    return (b[0] / a[0], b[1] / a[0], b[2] / a[0], a[1] / a[0], a[2] / a[0])


def _check_f(name: str, f: float, fs: float) -> float:
    f = float(f)
    if not (math.isfinite(f) and 0.0 < f < 0.5 * fs):
        raise ValueError(f"{name}: must be in (0, {0.5 * fs:g}) Hz (below Nyquist), got {f!r}")
    return f


def notch(f0: float, fs: float, width_hz: float | None = None, depth_db: float = 40.0) -> Section:
    """A notch at ``f0``: ``(s^2 + 2 z_n w s + w^2) / (s^2 + 2 z_d w s + w^2)``.

    Parameters
    ----------
    f0 : float
        Centre [Hz].
    fs : float
        Sample rate [Hz].
    width_hz : float, optional
        -3 dB width of the notch [Hz] (default ``f0 / 5``): ``z_d = width / (2 f0)``.
    depth_db : float, optional
        Attenuation at ``f0`` [dB] (default 40): ``z_n = z_d 10^(-depth/20)``.
    """
    f0 = _check_f("f0", f0, fs)
    width = f0 / 5.0 if width_hz is None else float(width_hz)
    if not (math.isfinite(width) and width > 0.0):
        raise ValueError(f"width_hz: must be > 0, got {width_hz!r}")
    if not (math.isfinite(depth_db) and depth_db > 0.0):
        raise ValueError(f"depth_db: must be > 0, got {depth_db!r}")
    w = 2.0 * math.pi * f0
    zd = width / (2.0 * f0)
    zn = zd * 10.0 ** (-depth_db / 20.0)
    return _bilinear((1.0, 2.0 * zn * w, w * w), (1.0, 2.0 * zd * w, w * w), fs, f0)


def lowpass(fc: float, fs: float, q: float = 1.0 / math.sqrt(2.0)) -> Section:
    """A second-order low-pass ``w^2 / (s^2 + (w/q) s + w^2)`` (Butterworth for the
    default ``q``).

    Parameters
    ----------
    fc : float
        Corner [Hz].
    fs : float
        Sample rate [Hz].
    q : float, optional
        Quality factor (default 1/sqrt(2)).
    """
    fc = _check_f("fc", fc, fs)
    if not (math.isfinite(q) and q > 0.0):
        raise ValueError(f"q: must be > 0, got {q!r}")
    w = 2.0 * math.pi * fc
    return _bilinear((0.0, 0.0, w * w), (1.0, w / q, w * w), fs, fc)


def leadlag(f_zero: float, f_pole: float, fs: float) -> Section:
    """A first-order lead (``f_zero < f_pole``) or lag (``f_zero > f_pole``) with unit DC
    gain: ``(s / w_z + 1) / (s / w_p + 1)``, prewarped at the geometric mean.

    Parameters
    ----------
    f_zero, f_pole : float
        Zero and pole [Hz].
    fs : float
        Sample rate [Hz].
    """
    fz = _check_f("f_zero", f_zero, fs)
    fp = _check_f("f_pole", f_pole, fs)
    wz, wp = 2.0 * math.pi * fz, 2.0 * math.pi * fp
    return _bilinear((0.0, 1.0 / wz, 1.0), (0.0, 1.0 / wp, 1.0), fs, math.sqrt(fz * fp))


def chain_response(sections: Sequence[Section], f_hz: Any, fs: float) -> np.ndarray:
    """The chain's frequency response at ``f_hz`` (complex).

    Parameters
    ----------
    sections : sequence of Section
        The chain.
    f_hz : array_like
        Frequencies [Hz].
    fs : float
        Sample rate [Hz].
    """
    zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) / fs)
    h = np.ones_like(zi)
    for b0, b1, b2, a1, a2 in sections:
        h = h * (b0 + b1 * zi + b2 * zi * zi) / (1.0 + a1 * zi + a2 * zi * zi)
    return h


def notches_from_frf(path: str | Path, fs: float, above_hz: float, *, depth_db: float = 40.0,
                     rel_width: float = 0.2, min_coherence: float = 0.9,
                     prominence_db: float = 6.0) -> list[tuple[float, Section]]:
    """One notch on each resonance of a measured ``frf.csv`` above ``above_hz`` (the modes
    the design model leaves out), centred on the peak (parabola in dB through it and its
    neighbours), ``rel_width * f`` wide.

    Parameters
    ----------
    path : str or Path
        ``frf.csv`` of ``piezoctl frf``.
    fs : float
        The loop's sample rate [Hz].
    above_hz : float
        Only peaks above it (e.g. 2x the modelled mode).
    depth_db, rel_width : float, optional
        Each notch's depth [dB] and -3 dB width relative to its frequency.
    min_coherence, prominence_db : float, optional
        Lines used, and how prominent a peak must be.

    Returns
    -------
    list of (float, Section)
        The peak frequency and its notch, lowest first (at most 8).

    Raises
    ------
    ValueError
        Not an frf.csv.
    """
    from scipy.signal import find_peaks

    from piezoctl.logs.frf_csv import read_frf_csv

    d = read_frf_csv(path)
    ok = d["coherence"] >= min_coherence
    f, mag = d["f_hz"][ok], 20.0 * np.log10(np.maximum(d["mag_m_per_v"][ok], 1e-300))
    idx, _ = find_peaks(mag, prominence=prominence_db)
    out = []
    for i in idx:
        fp = float(f[i])
        if 0 < i < f.size - 1:
            den = mag[i - 1] - 2.0 * mag[i] + mag[i + 1]
            if den != 0:
                fp += 0.5 * (mag[i - 1] - mag[i + 1]) / den * (f[i + 1] - f[i - 1]) / 2.0
        if fp > above_hz and fp < 0.5 * fs:
            out.append((fp, notch(fp, fs, rel_width * fp, depth_db)))
    return out[:MAX_SECTIONS]


#: The ``[filter]`` table of a controller preset: the law's filter stage on its command.
FILTER_SCHEMA: dict[str, Any] = dict.fromkeys((
    "notch_hz", "notch_width_hz", "notch_depth_db", "lowpass_hz", "lowpass_q",
    "lead_zero_hz", "lead_pole_hz", "source"))


def read_filter(root: Any, Ts: float) -> list[Section] | None:
    """The sections of a controller preset's ``[filter]`` (None without one): the notches
    (``notch_hz`` list; ``notch_width_hz`` list, default 0.2 f; ``notch_depth_db`` a number
    or a list, default 40), then a low-pass (``lowpass_hz``, ``lowpass_q`` default
    1/sqrt(2)), then a lead-lag (``lead_zero_hz`` and ``lead_pole_hz``), designed at
    ``1/Ts``.

    Parameters
    ----------
    root : piezoctl_core.config.Table
        The preset's root table (its keys already checked against :data:`FILTER_SCHEMA`).
    Ts : float
        The law's sample time [s].

    Raises
    ------
    ConfigError
        A value out of range (above Nyquist, a width <= 0, ...), naming ``filter.<key>``.
    """
    if not root.has("filter"):
        return None
    t = root.sub("filter")
    fs = 1.0 / Ts
    secs: list[Section] = []
    f0s = t.numbers("notch_hz", default=[], positive=True)
    n = len(f0s)
    widths = t.numbers("notch_width_hz", n, default=[0.2 * f for f in f0s], positive=True)
    depth = t.data.get("notch_depth_db", 40.0)
    depths = (t.numbers("notch_depth_db", n, positive=True) if isinstance(depth, list)
              else [t.number("notch_depth_db", 40.0, positive=True)] * n)
    for i, (f0, w, d) in enumerate(zip(f0s, widths, depths, strict=True)):
        try:
            secs.append(notch(f0, fs, w, d))
        except ValueError as exc:
            raise t.error(f"notch_hz[{i}]", str(exc).split(": ", 1)[-1]) from None
    if t.has("lowpass_hz"):
        try:
            secs.append(lowpass(t.number("lowpass_hz", positive=True), fs,
                                t.number("lowpass_q", 1.0 / math.sqrt(2.0), positive=True)))
        except ValueError as exc:
            raise t.error("lowpass_hz", str(exc).split(": ", 1)[-1]) from None
    elif t.has("lowpass_q"):
        raise t.error("lowpass_q", "needs lowpass_hz")
    if t.has("lead_zero_hz") or t.has("lead_pole_hz"):
        try:
            secs.append(leadlag(t.number("lead_zero_hz", positive=True),
                                t.number("lead_pole_hz", positive=True), fs))
        except ValueError as exc:
            raise t.error("lead_zero_hz", str(exc)) from None
    if len(secs) > MAX_SECTIONS:
        raise t.error("notch_hz", f"{len(secs)} sections: at most {MAX_SECTIONS}")
    return secs


def render_filter_table(notches: Sequence[tuple[float, float]], depth_db: float,
                        source: str = "") -> str:
    """A ``[filter]`` table of notches ``(f0, width)`` for a controller preset.

    Parameters
    ----------
    notches : sequence of (float, float)
        Centre and -3 dB width of each notch [Hz].
    depth_db : float
        Their depth [dB].
    source : str, optional
        Where they came from (``source = "..."``).
    """
    lines = ["[filter]"]
    if source:
        lines.append(f'source = "{source}"')
    lines.append("notch_hz = [" + ", ".join(f"{f:.6g}" for f, _ in notches) + "]")
    lines.append("notch_width_hz = [" + ", ".join(f"{w:.6g}" for _, w in notches) + "]")
    lines.append(f"notch_depth_db = {float(depth_db):g}")
    return "\n".join(lines) + "\n"


class BiquadChain:
    """The C chain (``pz_filter_t``) of the host library in one precision.

    Parameters
    ----------
    sections : sequence of Section
        At most 8 sections.
    precision : {"f32", "f64"}, optional
        The library build (float32 as on the MCU, default, or double).

    Raises
    ------
    ValueError
        More than 8 sections, or ``pz_filter_init`` refused them (a non-finite or unstable
        section).
    """

    def __init__(self, sections: Sequence[Section], precision: str = "f32") -> None:
        if precision == "f32":
            from piezoctl._pz_f32 import ffi, lib
        elif precision == "f64":
            from piezoctl._pz_f64 import ffi, lib
        else:
            raise ValueError(f"precision: must be 'f32' or 'f64', got {precision!r}")
        if len(sections) > lib.PZ_FILTER_MAX_SECTIONS:
            raise ValueError(f"sections: at most {lib.PZ_FILTER_MAX_SECTIONS}, got "
                             f"{len(sections)}")
        self._ffi, self._lib = ffi, lib
        self._p = ffi.new("pz_filter_params_t *")
        self._p.n_sections = len(sections)
        for i, sec in enumerate(sections):
            s = self._p.s[i]
            s.b0, s.b1, s.b2, s.a1, s.a2 = (float(v) for v in sec)
        self._f = ffi.new("pz_filter_t *")
        st = lib.pz_filter_init(self._f, self._p)
        if st != lib.PZ_OK:
            raise ValueError(f"pz_filter_init refused the sections (status 0x{st:04x}): a "
                             "non-finite coefficient or a pole on or outside the unit circle")
        self._y = ffi.new("pz_real *")

    def reset(self) -> None:
        """Zero the state."""
        self._lib.pz_filter_reset(self._f)

    def step(self, x: float) -> tuple[float, int]:
        """One sample: ``(y, status)``.

        Parameters
        ----------
        x : float
            The input.
        """
        st = self._lib.pz_filter_step(self._f, x, self._y)
        return float(self._y[0]), int(st)

    def run(self, x: Any) -> np.ndarray:
        """Filter a sequence (one C step per sample); the outputs.

        Parameters
        ----------
        x : array_like
            The inputs.
        """
        return np.array([self.step(float(v))[0] for v in np.asarray(x, dtype=float)])
