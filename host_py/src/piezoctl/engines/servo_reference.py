"""In-process float32 twin of the firmware's servo, with the same front end.

The reference the QEMU servo run is compared with: the emulator's
:class:`piezoctl_emulator.frontend_bridge.ServoWorld` (plant, devices, ADC and DAC -- the
very objects the bridge uses, so the same seeded noise), and per sample exactly what
``controller_c/firmware/servo.c`` does, with the host's float32 cffi build of the same C
observer and controller:

    codes -> SI in float32 ((code - mid) * lsb, as board/frontend.h) -> plausibility ->
    r_k = float32(exp.reference(k Ts)) (the sequence ``sim`` feeds its controller) ->
    observer correct -> ICSMC -> the law's filter stage when the preset has ``[filter]``
    (the same C chain, clipped at the law's u_limit: FILT_* on the target) ->
    VOLTAGE_LIMIT clamp -> DAC code (fe_volts_to_dac, in float32) -> observer predict(u)

so the difference to the target is only what the two compilers and libms do differently.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["dac_code", "simulate_servo", "twin_deviation"]

F32 = np.float32


def dac_code(volts: float, dac_lsb: float, bits: int = 12) -> int:
    """``fe_volts_to_dac`` of board/frontend.h, in float32 arithmetic.

    Parameters
    ----------
    volts : float
        Commanded voltage [V].
    dac_lsb : float
        One DAC step [V].
    bits : int, optional
        DAC resolution.
    """
    mid = 1 << (bits - 1)
    top = (1 << bits) - 1
    v = F32(volts)
    if v != v:
        return mid
    c = F32(v / F32(dac_lsb))
    if c >= F32(top - mid):
        return top
    if c <= F32(-mid):
        return 0
    n = int(F32(c + (F32(0.5) if c >= 0 else F32(-0.5))))
    return n + mid


def simulate_servo(exp: Any, devices: Any = None, *, observer: str = "paper_kalman",
                   u_limit: float = 80.0, n: int | None = None,
                   frontend: Any = None, learning: Any = None,
                   learn_from: int = 0, target_ff: bool = False) -> dict[str, np.ndarray]:
    """Run ``exp`` as the servo would; the log columns the target records, by name.

    Returns ``r, y, u, u_unsat, q, qdot, Q, Qdot, s, z, fhat, status, dac, y_true`` per
    sample (``y`` is the measured tip, as on the target).

    Parameters
    ----------
    exp : Setup or Experiment
        The resolved setup of the twin (:func:`piezoctl.setup.resolve` with
        ``precision="f32"``: its float32 law and observer), or the experiment, resolved so.
    devices : DeviceConfig, optional
        The bench's devices (default ideal).
    observer : str, optional
        Observer preset (with an Experiment; a Setup names its observer).
    u_limit : float, optional
        The servo's output limit [V].
    n : int, optional
        Samples to run (default ``exp.n_steps``).
    frontend : FrontEndConfig, optional
        The target's ADC/DAC front end (default the board's).
    learning : piezoctl.laws.learning.Ilc, optional
        The learning feedforward (docs/learning.md): per sample its correction c is added
        to the reference the law sees (r + c, float32), it learns from the measured error
        r - y; a sample after a saturated one teaches nothing. Column ``c`` holds it. A law
        with a reference feedforward (``icsmc_ff``) then follows the experiment's
        feedforward reference and its derivatives
        (:func:`piezoctl.laws.ffref.feedforward_reference`), the correction added to its r.
    learn_from : int, optional
        The sample the learning starts at (before it: no correction; a whole number of
        periods after the reference's start keeps the table in phase).
    target_ff : bool, optional
        A law with a reference feedforward follows the rows the target's servo is uploaded
        (:func:`piezoctl.engines.target_config.feedforward_table`, float32, the lead-in then
        one period looped), with or without learning: what the QEMU servo runs, to the bit.
    """
    from piezoctl_emulator.frontend_bridge import ServoWorld

    from piezoctl.setup import Setup, resolve

    setup = exp if isinstance(exp, Setup) else resolve(exp, observer=observer, precision="f32",
                                                       strict=False)
    if setup.experiment.precision != "f32" or setup.observer is None:
        raise ValueError("simulate_servo: the twin runs the float32 law and observer; "
                         "resolve(..., observer=..., precision='f32')")
    exp = exp.experiment if isinstance(exp, Setup) else exp
    world = ServoWorld(exp, devices, frontend)
    fe = world.fe
    ctrl, obs = setup.law, setup.observer
    n = exp.n_steps if n is None else n
    lsb = (F32(fe.tip_lsb), F32(fe.charge_lsb), F32(fe.current_lsb))
    lim = F32(u_limit)
    cols = {c: np.zeros(n) for c in ("r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot", "s",
                                     "z", "fhat", "status", "dac", "y_true", "c")}
    step_ff = (getattr(ctrl, "step_ff", None) if learning is not None or target_ff
               else None)
    ff_rows = None
    if step_ff is not None:
        from piezoctl.laws.ffref import feedforward_reference
        if target_ff:
            from piezoctl.engines.target_config import feedforward_row, feedforward_table

            ff_rows, ff_loop = feedforward_table(exp, ctrl.params.smooth_s)
    held = False
    # a periodic table wave with learning plays one period again and again on the target
    # (engines.target_config): its r is the period's sample k mod n, to the bit
    wrap = (exp.learning["n"] if learning is not None and exp.reference.t0 == 0
            and (exp.reference.wave is not None or exp.reference.kind in ("sine", "square"))
            else 0)
    for k in range(n):
        codes = world.codes()
        meas = tuple(float(F32(c - fe.mid) * lsb[i]) for i, c in enumerate(codes))
        r = float(F32(exp.reference((k % wrap if wrap else k) * exp.Ts)))
        x = obs.correct(meas).x
        c_k = 0.0
        if learning is not None and k >= learn_from:
            c_k = learning.step(float(F32(F32(r) - F32(meas[0]))), held)
        if step_ff is not None:
            rf = (feedforward_reference(exp.reference, k * exp.Ts, ctrl.params.smooth_s)
                  if ff_rows is None else
                  [float(v) for v in ff_rows[feedforward_row(k, len(ff_rows), ff_loop)]])
            out = step_ff(x, float(F32(F32(rf[0]) + F32(c_k))), rf[1:])
        elif learning is not None:
            out = ctrl.step(x, float(F32(F32(r) + F32(c_k))))
        else:
            out = ctrl.step(x, r)
        u = F32(out.u)
        status = int(out.status) & 0x0FFF
        if u > lim:
            u, status = lim, status | 0x0100
        elif u < -lim:
            u, status = -lim, status | 0x0100
        held = bool(status & 0x0100)
        code = dac_code(float(u), fe.dac_lsb, fe.dac_bits)
        v_dac = F32(code - fe.dac_mid) * F32(fe.dac_lsb)  # servo.c dac_safe
        if v_dac > lim:
            code = dac_code(float(F32(u - F32(fe.dac_lsb))), fe.dac_lsb, fe.dac_bits)
        elif v_dac < -lim:
            code = dac_code(float(F32(u + F32(fe.dac_lsb))), fe.dac_lsb, fe.dac_bits)
        obs.predict(float(u))
        for name, v in (("r", r), ("y", meas[0]), ("u", float(u)), ("u_unsat", out.u_unsat),
                        ("q", x[0]), ("qdot", x[1]), ("Q", x[2]), ("Qdot", x[3]),
                        ("s", out.s), ("z", out.z), ("fhat", out.fhat), ("status", status),
                        ("dac", code), ("y_true", world.true_tip()), ("c", c_k)):
            cols[name][k] = v
        world.advance(code)
    return cols


def twin_deviation(exp: Any, bench: dict[str, Any], log: Any,
                   observer: str = "paper_kalman",
                   learning: dict[str, Any] | None = None) -> dict[str, float]:
    """How far a target's log is from the twin with the same devices.

    For ``make hil-servo`` (:mod:`piezoctl.engines.hil_servo`), which compares the
    target's log with the twin without the emulator's device classes.

    Parameters
    ----------
    exp : Experiment
        The experiment the target ran.
    bench : dict
        The emulated devices as a ``[bench]`` table
        (:meth:`piezoctl_emulator.devices.DeviceConfig.from_dict`).
    log : mapping
        The target's log columns ``u`` [V] and ``y`` [m], one value per sample.
    observer : str, optional
        The observer preset the target ran.
    learning : dict, optional
        The learning the target ran (``metrics["learning"]`` of its run:
        :func:`piezoctl.engines.target.read_learning`); the twin runs the same.

    Returns
    -------
    dict
        ``max_abs_du_V`` and ``max_abs_dy_m``: the largest |difference| in u and in y.
    """
    from piezoctl_emulator.devices import DeviceConfig

    ilc, learn_from = None, 0
    if learning is not None:  # the learning as run_on_target uploaded it
        from piezoctl.laws.learning import Ilc, IlcParams

        params = IlcParams(n=learning["n"], L=tuple(complex(a, b) for a, b in
                                                    zip(learning["L_re"], learning["L_im"],
                                                        strict=True)),
                           Q=tuple(learning["Q"]), limit=learning["limit"],
                           grow=learning["grow"], periods=learning["periods"],
                           table=learning.get("table"))  # the table it started from
        ilc, learn_from = Ilc(params, "f32"), int(learning["start"])
    ref = simulate_servo(exp, DeviceConfig.from_dict(bench), observer=observer,
                         learning=ilc, learn_from=learn_from, target_ff=True)
    return {"max_abs_du_V": float(np.max(np.abs(np.asarray(log["u"]) - ref["u"]))),
            "max_abs_dy_m": float(np.max(np.abs(np.asarray(log["y"]) - ref["y"])))}
