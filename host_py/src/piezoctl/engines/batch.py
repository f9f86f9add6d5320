"""A whole experiment in C: ``host_py/csrc/pz_batch.c`` runs controller_c's controller (and
observer) against the emulator's C plant with no Python per step, and writes the record
into numpy arrays.

:func:`piezoctl.engines.sim.simulate` uses it by default (``engine="c"``); its Python loop over
:class:`piezoctl_emulator.plant.Plant` stays the reference (``engine="python"``). The C
loop keeps the Python loop's order of operations and its conversions to ``pz_real``, so
the two give the same log to the last bit (except the wall-clock columns).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from piezoctl_emulator.cplant import c_params
from piezoctl_emulator.disturbance import NoDisturbance, StepDisturbance

from piezoctl.laws import c_kind
from piezoctl.laws.controller import backend
from piezoctl.logs.recorder import COLUMNS

__all__ = ["ENGINES", "BatchRun", "device_noise", "disturbance_series", "drive_series",
           "reference_series", "run_batch", "supported"]

#: ``engine`` values of :func:`piezoctl.engines.sim.simulate` and the CLI.
ENGINES = ("c", "python")


_OPEN_LOOP = 0  # PZ_LAW_NONE

#: Steps per C call: a chunk is a few ms of C, so the log can be written as the run goes.
CHUNK_STEPS = 5000


def _batch_kind(ctrl: Any) -> int | None:
    # the law's id in the C table (pz/pz_laws.h); PZ_LAW_NONE (0) for the open loop: u = 0 V
    # or the drive waveform (precomputed, :func:`drive_series`), no C instance
    return c_kind(ctrl, backend("f64").lib)


def supported(ctrl: Any, obs: Any = None) -> bool:
    """True when the C loop can run this controller (a controller_c kind or the open
    loop) and observer (the controller's precision build).

    Parameters
    ----------
    ctrl : Controller
        The controller.
    obs : Observer, optional
        The observer (None: the controller sees the true state).
    """
    kind = _batch_kind(ctrl)
    if kind is None:
        return False
    if obs is not None and kind != _OPEN_LOOP and obs.ffi is not ctrl.ffi:
        return False
    return True


def reference_series(ref: Callable[[float], float], n: int, Ts: float) -> np.ndarray:
    """``ref(k*Ts)`` for k = 0..n-1, bit-identical to calling ``ref`` per step.

    Step, square and zero references (:class:`piezoctl_core.experiment.Reference`) are
    evaluated with numpy by the same expressions; anything else (a sine: ``math.sin``
    and ``np.sin`` may round differently) by calling it.

    Parameters
    ----------
    ref : callable
        ``ref(t) -> r`` [m], e.g. :class:`piezoctl_core.experiment.Reference`.
    n : int
        Number of steps.
    Ts : float
        Control period [s].
    """
    t = np.arange(n, dtype=np.float64) * Ts
    kind = getattr(ref, "kind", None)
    if kind == "zero":
        return np.zeros(n)
    if kind == "step":
        return np.where(t < ref.t0, ref.offset, ref.offset + ref.amplitude)
    if kind == "square":
        frac = np.fmod((t - ref.t0) * ref.frequency, 1.0)  # = Python's % for t >= t0
        val = ref.offset + np.where(frac < 0.5, ref.amplitude, -ref.amplitude)
        return np.where(t < ref.t0, ref.offset, val)
    return np.fromiter((ref(k * Ts) for k in range(n)), dtype=np.float64, count=n)


def drive_series(ctrl: Any, n: int) -> np.ndarray | None:
    """The open-loop drive ``w(k Ts)`` for k = 0..n-1 of an ``OpenLoop`` controller (None
    without a drive), evaluated exactly as :meth:`piezoctl.open_loop.OpenLoop.step` does
    (same call, same ``k * Ts`` product): the C loop clips it to ``±u_limit`` itself.

    Parameters
    ----------
    ctrl : Controller
        The controller (an ``OpenLoop`` with a drive, or any other: None).
    n : int
        Number of steps.
    """
    w = ctrl.params.drive
    if w is None:
        return None
    Ts = ctrl.params.Ts
    return np.fromiter((w(k * Ts) for k in range(n)), dtype=np.float64, count=n)


def disturbance_series(dist: Any, n: int, Ts: float) -> np.ndarray:
    """``dist.value(k*Ts)`` for k = 0..n-1 (step and none vectorised, the rest called).

    Parameters
    ----------
    dist : Disturbance
        The experiment's disturbance (``value(t)`` -> F_m [N]).
    n : int
        Number of steps.
    Ts : float
        Control period [s].
    """
    if isinstance(dist, NoDisturbance):
        return np.zeros(n)
    t = np.arange(n, dtype=np.float64) * Ts
    if isinstance(dist, StepDisturbance):
        return np.where(t >= dist.t0 - 1e-12, dist.amplitude, 0.0)
    return np.fromiter((dist.value(k * Ts) for k in range(n)), dtype=np.float64, count=n)


@dataclass
class BatchRun:
    """The record of a C run: ``rec`` (n, 16) in the order of ``COLUMNS``, and the true
    plant states (n, 4) when an observer was in the loop (else None). With the bench's
    devices in the loop: ``meas`` (n, 4), per sample the readings of tip [m], charge [C],
    current [A] the observer got and the voltage the amplifier applied over the period
    [V]; ``range_samples``, the samples whose tip reading was out of the sensor's range;
    with the learning feedforward ``c`` (n,), its correction per sample [m]."""

    rec: np.ndarray
    x_true: np.ndarray | None
    nonfinite_plant_inputs: int
    meas: np.ndarray | None = None
    range_samples: int = 0
    c: np.ndarray | None = None

    def log(self) -> dict[str, np.ndarray]:
        """The record by column name (views into ``rec``)."""
        return {c: self.rec[:, i] for i, c in enumerate(COLUMNS)}


def device_noise(devices: Any, n: int) -> np.ndarray:
    """The (n, 3) sensor noise of tip, charge and current for samples 0..n-1 that the
    emulated bench draws (:class:`piezoctl_emulator.bench.EmulatedBench`: the charge
    amplifier's generator 0, the displacement sensor's 1, the current monitor's 2 of
    ``devices.seed``, one draw per sample and none for a channel without noise), so the C
    loop's readings are the bench's to the last bit.

    Parameters
    ----------
    devices : piezoctl_emulator.devices.DeviceConfig
    n : int

    Returns
    -------
    ndarray, shape (n, 3)
    """
    out = np.zeros((n, 3))
    for col, (gen, rms) in enumerate(((1, devices.sensor_noise_m), (0, devices.charge_noise_c),
                                      (2, devices.current_noise_a))):
        if rms > 0.0:
            out[:, col] = rms * devices._rng(gen).standard_normal(n)
    return out


def _devices_struct(ffi: Any, devices: Any, Ts: float, noise: np.ndarray,
                    meas: np.ndarray, keep: list) -> Any:
    """The ``pz_batch_devices_t`` of a :class:`~piezoctl_emulator.devices.DeviceConfig`
    (the numbers :class:`~piezoctl_emulator.devices.Amplifier` derives from it)."""
    from piezoctl_emulator.devices import RAIL_V

    d = ffi.new("pz_batch_devices_t *")
    rail = min(devices.amp_rail_v, RAIL_V)
    bw, sl = devices.amp_bandwidth_hz, devices.amp_slew_v_per_s
    d.amp_gain, d.amp_limit, d.amp_rail = devices.amp_gain, rail, rail
    d.amp_a = 0.0 if math.isinf(bw) else math.exp(-2.0 * math.pi * bw * Ts)
    d.amp_dv_max = math.inf if math.isinf(sl) else sl * Ts
    d.amp_v = 0.0
    d.charge_gain = 1.0 + devices.charge_gain_error
    d.charge_offset, d.charge_drift = devices.charge_offset_c, devices.charge_drift_c_per_s
    d.charge_res, d.tip_res = devices.charge_resolution_c, devices.sensor_resolution_m
    d.tip_range, d.current_res = devices.sensor_range_m, devices.current_resolution_a
    keep += [ffi.from_buffer("double[]", noise), ffi.from_buffer("double[]", meas)]
    d.noise, d.meas = keep[-2], keep[-1]
    d.range_samples = 0
    return d


def run_batch(ctrl: Any, obs: Any, plant_params: Any, hysteresis: Any, *, Ts: float,
              n: int, substeps: int, x0: Any, r: np.ndarray, f_m: np.ndarray,
              precision: str = "f64", perturb: np.ndarray | None = None,
              on_chunk: Callable[[np.ndarray, int, int], None] | None = None,
              chunk_steps: int = CHUNK_STEPS, timing: bool = True,
              command_delay: int = 0, devices: Any = None, learning: Any = None) -> BatchRun:
    """Run ``n`` steps of the closed loop in C.

    Parameters
    ----------
    ctrl : CController or OpenLoop
        Controller, reset (its C instance is stepped in place).
    obs : Observer or None
        Observer, reset; None: the controller sees the true state.
    plant_params : PlantParams
        Plant coefficients.
    hysteresis : MRCModel or None
        The plant's hysteresis f(Q) parameters (None: linear).
    Ts, n, substeps, x0
        Period (s), steps, RK4 sub-steps, initial state.
    r, f_m : ndarray, shape (n,)
        Reference (m) and disturbance force (N) per step.
    precision : {"f64", "f32"}
        Build of controller_c (that of ``ctrl``).
    perturb : ndarray, shape (n, 3), optional
        Added to the observer's measurements (tip, Q, dQ/dt).
    on_chunk : callable, optional
        ``on_chunk(rec, k0, k1)`` after each chunk of steps ``k0..k1-1`` (recorder, progress).
    chunk_steps : int
        Steps per C call.
    timing : bool
        Fill ``t_wall`` and ``latency`` from the wall clock (two clock reads per step);
        False leaves them NaN (sweeps).
    command_delay : int
        Periods between computing a command and applying it (0 V before the first),
        0..``PZ_BATCH_DELAY_MAX``; the record's ``u`` is the computed command.
    devices : piezoctl_emulator.devices.DeviceConfig, optional
        The bench's devices in the loop (needs ``obs``): the observer reads the sensors
        (noise of :func:`device_noise`, gain error, drift, quantisation, the tip's range)
        and the plant gets the amplifier's output (gain, bandwidth, slew rate, rails), as
        ``piezoctl run --transport inproc --bench ...`` in lockstep; None: ideal sensors
        and amplifier.
    learning : piezoctl.engines.learning_host.HostLearning, optional
        The learning feedforward (``[learning]``): its C instance stepped per sample by
        the C loop (pz_batch.h), from ``learning.start`` on; the corrections are in the
        result's ``c``, ``learning.frozen_at`` is set.

    Returns
    -------
    BatchRun

    Raises
    ------
    ValueError
        When the controller/observer is not one the C loop runs (see :func:`supported`).
    """
    kind = _batch_kind(ctrl)
    if kind is None or not supported(ctrl, obs):
        raise ValueError(f"the C loop cannot run {type(ctrl).__name__}; use engine='python'")
    if kind == _OPEN_LOOP:
        ffi, lib = backend(precision).ffi, backend(precision).lib
    else:
        ffi, lib = ctrl.ffi, ctrl.lib
    if obs is not None and obs.ffi is not ffi:
        raise ValueError("observer and controller must use the same precision build")
    plant_p = c_params(plant_params, hysteresis, Ts, substeps, cffi_ffi=ffi)
    plant = ffi.new("pz_emu_plant_t *")
    if lib.pz_emu_plant_init(plant, plant_p) != lib.PZ_EMU_OK:
        raise ValueError("pz_emu_plant_init rejected the plant parameters")
    x0_c = ffi.new("double[4]", [float(v) for v in x0])
    if not all(math.isfinite(v) for v in x0_c):
        raise ValueError(f"x0: must be 4 finite numbers, got {x0!r}")
    lib.pz_emu_plant_reset(plant, x0_c)
    r = np.ascontiguousarray(r, dtype=np.float64)
    f_m = np.ascontiguousarray(f_m, dtype=np.float64)
    if r.shape != (n,) or f_m.shape != (n,):
        raise ValueError(f"r and f_m: need {n} values each, got {r.shape} and {f_m.shape}")
    rec = np.zeros((n, int(lib.PZ_BATCH_NCOL)))
    x_true = np.zeros((n, 4)) if obs is not None else None
    b = ffi.new("pz_batch_t *")
    b.kind = kind
    b.ctrl = ctrl._inst if kind != _OPEN_LOOP else ffi.NULL
    b.obs = obs._inst if obs is not None else ffi.NULL
    b.plant = plant
    keep = [ffi.from_buffer("double[]", r), ffi.from_buffer("double[]", f_m),
            ffi.from_buffer("double[]", rec)]
    b.r, b.f_m, b.rec = keep
    if perturb is not None:
        perturb = np.ascontiguousarray(perturb, dtype=np.float64)
        if perturb.shape != (n, 3):
            raise ValueError(f"perturb: need shape ({n}, 3), got {perturb.shape}")
        keep.append(ffi.from_buffer("double[]", perturb))
        b.perturb = keep[-1]
    if x_true is not None:
        keep.append(ffi.from_buffer("double[]", x_true))
        b.x_true = keep[-1]
    if kind == _OPEN_LOOP:
        drive = drive_series(ctrl, n)
        if drive is not None:
            keep.append(ffi.from_buffer("double[]", drive))
            b.drive, b.u_limit = keep[-1], float(ctrl.params.u_limit)
    if lib.pz_law_takes_ff(kind):
        # the feedforward reference the Python loop's IcsmcFf.step takes, k = 0..n-1
        rf = ctrl.feedforward_series(n)
        if rf is not None:
            keep.append(ffi.from_buffer("double[]", np.ascontiguousarray(rf, dtype=np.float64)))
            b.rd = keep[-1]
    sections = getattr(ctrl, "u_filter", None)
    if sections and kind != _OPEN_LOOP:  # the law's filter stage on its command
        fp = ffi.new("pz_filter_params_t *")
        fp.n_sections = len(sections)
        for i, sec in enumerate(sections):
            fp.s[i].b0, fp.s[i].b1, fp.s[i].b2, fp.s[i].a1, fp.s[i].a2 = sec
        filt = ffi.new("pz_filter_t *")
        if lib.pz_filter_init(filt, fp) != lib.PZ_OK:
            raise ValueError("pz_filter_init rejected the controller's [filter] sections")
        keep += [fp, filt]
        b.filt_u, b.filt_limit = filt, float(ctrl.params.u_limit)
    if not 0 <= int(command_delay) <= int(lib.PZ_BATCH_DELAY_MAX):
        raise ValueError(f"command_delay: must be 0..{int(lib.PZ_BATCH_DELAY_MAX)} periods, "
                         f"got {command_delay!r}")
    b.delay = int(command_delay)
    meas = None
    if devices is not None:
        if obs is None:
            raise ValueError("devices: the bench's sensors feed an observer; give obs")
        meas = np.zeros((n, 4))
        dev = _devices_struct(ffi, devices, Ts, device_noise(devices, n), meas, keep)
        keep.append(dev)
        b.dev = dev
    c_rec = None
    if learning is not None:
        if kind == _OPEN_LOOP or learning.ilc.ffi is not ffi:
            raise ValueError("learning: needs a closed-loop law of the same precision build")
        c_rec = np.zeros(n)
        keep.append(ffi.from_buffer("double[]", c_rec))
        b.ilc, b.ilc_from, b.c_rec = learning.ilc._inst, int(learning.start), keep[-1]
        b.ilc_frozen_k, b.ilc_held = 0xFFFFFFFF, 0
    b.Ts, b.n, b.k, b.timing = Ts, n, 0, int(bool(timing))
    while b.k < n:
        k0 = b.k
        if lib.pz_batch_run(b, chunk_steps) == 0:
            raise RuntimeError("pz_batch_run made no progress")  # pragma: no cover
        if on_chunk is not None:
            on_chunk(rec, k0, b.k)
    if learning is not None:
        learning.from_c(int(b.ilc_frozen_k))
    return BatchRun(rec, x_true, int(plant.nonfinite_inputs), meas,
                    int(b.dev.range_samples) if meas is not None else 0, c_rec)
