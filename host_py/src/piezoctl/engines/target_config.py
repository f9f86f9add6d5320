"""What the host sets on the target for an experiment: the recorder channels and servo
constants, the wave generator's parameters (:func:`wave_config`, :func:`table_wave`), the
recorder's (:func:`recorder_config`), and the experiments the servo refuses
(:func:`refuse_feedforward`)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CHANNELS", "SERVO_STATES", "feedforward_row", "feedforward_table",
           "recorder_config", "refuse_feedforward", "table_wave",
           "wave_config"]

#: Recorder channels, bit i of REC_CHANNELS (controller_c/firmware/recorder.h).
CHANNELS = ("r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot", "s", "z", "fhat", "status",
            "Q_meas", "Qdot_meas")
#: SERVO_STATE values.
SERVO_STATES = ("idle", "armed", "running", "ramp", "fault")
WAVE_KINDS = {"zero": 0, "step": 1, "square": 2, "sine": 3, "chirp": 4, "table": 5}
#: Reference kinds the wave generator computes itself; the others go through the table.
GENERATED_KINDS = ("zero", "step", "square", "sine")
#: Points of the firmware's wave table (``WAVE_TABLE_MAX`` in firmware/wave.h).
WAVE_TABLE_POINTS = 4096
CMD_ARM, CMD_STOP, CMD_TRIGGER, CMD_CLEAR = 1.0, 2.0, 3.0, 4.0
#: Default channels: everything log.csv has (r .. status).
DEFAULT_CHANNELS = CHANNELS[:12]


#: Servo flags in the recorder's status channel (status | flags << 16, recorder.h).
FLAG_FAULT, FLAG_RAMP = 0x01 << 16, 0x02 << 16
_STATUS = CHANNELS.index("status")


def refuse_feedforward(exp: Any, what: str, servo: bool = False) -> None:
    """Refuse, before any port is opened, an experiment whose controller is the
    feedforward ICSMC (kind ``icsmc_ff``) where it does not run (the co-processor of
    ``run --remote`` steps the feedback law alone; the servo, ``servo=True``, runs it from
    :func:`feedforward_table`); or an ``open_loop`` (a ``[controller.drive]`` the target
    would not play).

    Parameters
    ----------
    exp : piezoctl_core.experiment.Experiment
        The experiment to run or upload.
    what : str
        The command, for the message (e.g. ``"target run"``).
    servo : bool, optional
        The firmware servo (``target run`` / ``target upload``): icsmc_ff is accepted.

    Raises
    ------
    ConfigError
        One line naming the controller, its kind and what to use instead (exit 2).
    """
    from piezoctl_core.config import ConfigError

    from piezoctl.laws.controller import controller_kind

    path, kind = controller_kind(exp.controller)
    if kind == "icsmc_ff" and not servo:
        raise ConfigError(path, "controller.kind",
                          f"{what}: controller {exp.controller!r} is kind icsmc_ff (reference "
                          "feedforward), which the firmware co-processor does not run "
                          "(feedback only): run it on the target's servo (`piezoctl target "
                          "run`), or with the host loop `piezoctl run` / `piezoctl sim`")
    if kind == "open_loop":  # a drive would not be played: refuse, never 0 V instead
        raise ConfigError(path, "controller.kind",
                          f"{what}: controller {exp.controller!r} is kind open_loop (an "
                          "open-loop drive or 0 V), which the firmware servo does not play "
                          "(it runs the ICSMC): run the drive with the host loop "
                          "`piezoctl run` (serial, TCP, inproc) or `piezoctl sim`")
    from piezoctl_core.config import load_toml

    if not servo and "filter" in load_toml(path):  # the servo runs it (FILT_*), not the
        # co-processor's ControlRequest step of run --remote
        raise ConfigError(path, "filter",
                          f"{what}: controller {exp.controller!r} has a [filter] stage, which "
                          "the firmware co-processor does not run (it would be dropped): run "
                          "it on the target's servo (`piezoctl target run`), or with the host "
                          "loop `piezoctl run` / `piezoctl sim`")


def _f32(x: float) -> float:
    return float(np.float32(x))


def feedforward_table(exp: Any, smooth_s: float) -> tuple[np.ndarray, int]:
    """The servo's reference-feedforward table (``FF_*``, docs/learning.md): rows
    r_f and its derivatives 1..4 in float32, one a sample from the arm
    (:func:`piezoctl.laws.ffref.feedforward_reference` at ``k Ts``), and the row the
    servo plays on from after the last (``FF_LOOP``).

    A periodic reference from ``t0 = 0`` (with ``[learning]``: its period ``n``; else a sine or
    square of a whole number ``n`` of samples per period): the whole periods that cover the
    smoothing, then one period, looped. Anything else: the run's samples, the last row held.

    Parameters
    ----------
    exp : Experiment
        The experiment.
    smooth_s : float
        The law's ``[feedforward] smooth_s`` [s].

    Returns
    -------
    (ndarray of shape (N, 5), int)
        The rows and ``FF_LOOP``.
    """
    from piezoctl.laws.ffref import feedforward_reference

    ref = exp.reference
    lr = getattr(exp, "learning", None)
    per = 0.0
    if ref.t0 == 0 and lr is not None:  # the learning's period (checked periodic)
        per = float(lr["n"])
    elif ref.t0 == 0 and ref.kind in ("sine", "square") and ref.wave is None:
        per = exp.rate_hz / ref.frequency
    if per and abs(per - round(per)) < 1e-9 and round(per) >= 2:
        n = round(per)
        lead = n * max(1, int(np.ceil(smooth_s * exp.rate_hz / n - 1e-9)))
        total, loop = lead + n, lead
    else:
        total = exp.n_steps
        loop = total - 1
    rows = np.array([feedforward_reference(ref, k * exp.Ts, smooth_s) for k in range(total)],
                    dtype=np.float32)
    return rows, loop


def feedforward_row(k: int, n_rows: int, loop: int) -> int:
    """The table row the servo feeds at sample ``k`` after the arm (``ff_k`` of servo.c).

    Parameters
    ----------
    k : int
        Sample since the arm.
    n_rows : int
        ``FF_N``.
    loop : int
        ``FF_LOOP``.
    """
    return k if k < n_rows else loop + (k - n_rows) % (n_rows - loop)


def wave_config(exp: Any) -> tuple[dict[str, float], list[float] | None]:
    """The wave-generator parameters (``WAVE_*`` names) that play ``exp.reference``.

    Step: a delay of ``k0`` samples (the first ``k`` with ``k Ts >= t0``, as ``sim``).
    Square: period ``rate / frequency`` samples (must be an integer, even). Sine: period
    ``rate / frequency`` samples and the phase. Zero: kind 0. The excitation kinds
    (chirp, multisine, PRBS, triangle, CSV) are sampled at the control rate into the wave
    table, played once from the first sample. With ``[learning]`` a periodic reference
    (sine, square, triangle, multisine from t = 0) is one period of the table played
    forever, so that its r is the host's to the bit. Returns ``(params, table)``: ``table``
    is None for the kinds generated on the target, else the points to upload.

    Raises
    ------
    ValueError
        A square wave of a non-integer or odd number of samples, or an excitation longer
        than the wave table (:data:`WAVE_TABLE_POINTS` samples).
    """
    ref = exp.reference
    Ts = exp.Ts
    lr = getattr(exp, "learning", None)
    if ref.kind not in GENERATED_KINDS or (lr is not None and ref.kind in ("sine", "square")
                                           and ref.t0 == 0 and lr["n"] <= WAVE_TABLE_POINTS):
        return _sampled_wave(exp)  # with learning: one period of the table, repeated
    p: dict[str, float] = {"WAVE_KIND": WAVE_KINDS[ref.kind], "WAVE_AMPLITUDE":
                           ref.amplitude, "WAVE_OFFSET": ref.offset, "WAVE_RATE_DIV": 1,
                           "WAVE_REPEAT": 0, "WAVE_TRIGGER": 0, "WAVE_PHASE": ref.phase}
    if ref.kind == "zero":
        p.update(WAVE_AMPLITUDE=0.0, WAVE_OFFSET=0.0, WAVE_PHASE=0.0)
        return p, None
    k0 = 0
    while k0 * Ts < ref.t0:
        k0 += 1
    p["WAVE_DELAY"] = k0
    if ref.kind in ("square", "sine"):
        period = exp.rate_hz / ref.frequency
        if ref.kind == "square" and (abs(period - round(period)) > 1e-9 or round(period) % 2):
            raise ValueError(f"{exp.name}: reference.frequency {ref.frequency:g} Hz: the "
                             "target plays a square wave of an even whole number of samples")
        p["WAVE_PERIOD"] = round(period) if ref.kind == "square" else period
    return p, None


def _sampled_wave(exp: Any) -> tuple[dict[str, float], list[float]]:
    lr = getattr(exp, "learning", None)
    if lr is not None and exp.reference.t0 == 0 and lr["n"] <= WAVE_TABLE_POINTS:
        # a periodic reference with learning: one period, repeated (the learning's period)
        period = [float(exp.reference(k * exp.Ts)) for k in range(lr["n"])]
        return table_wave(period, repeat=0)
    n = exp.n_steps
    if n > WAVE_TABLE_POINTS:
        raise ValueError(
            f"{exp.name}: a {exp.reference.kind} reference is played from the target's wave "
            f"table, which holds {WAVE_TABLE_POINTS} samples; this run needs {n} "
            f"({exp.duration:g} s at {exp.rate_hz:g} Hz): shorten it to "
            f"{WAVE_TABLE_POINTS / exp.rate_hz:g} s (--duration) or run it with sim / run")
    values = [float(exp.reference(k * exp.Ts)) for k in range(n)]
    return table_wave(values)


def table_wave(values: list[float], rate_div: int = 1, repeat: int = 1,
               delay: int = 0) -> tuple[dict[str, float], list[float]]:
    """Wave parameters for an uploaded table played ``repeat`` times (amplitude 1).

    Parameters
    ----------
    values : list of float
        The table, one point per played sample [m].
    rate_div : int, optional
        Samples per table point.
    repeat : int, optional
        Times the table is played (0: forever).
    delay : int, optional
        Samples before the table starts.
    """
    return ({"WAVE_KIND": WAVE_KINDS["table"], "WAVE_AMPLITUDE": 1.0, "WAVE_OFFSET": 0.0,
             "WAVE_RATE_DIV": rate_div, "WAVE_REPEAT": repeat, "WAVE_TRIGGER": 0,
             "WAVE_DELAY": delay, "WAVE_TABLE_LEN": len(values)}, list(values))


def recorder_config(channels: tuple[str, ...] = DEFAULT_CHANNELS, rate_div: int = 1,
                    trigger: str = "wave", length: int = 0, thresh_channel: str = "y",
                    threshold: float = 0.0) -> dict[str, float]:
    """Recorder parameters (``REC_*`` names).

    Parameters
    ----------
    channels : tuple of str, optional
        Recorded channels, names of :data:`CHANNELS` (default: every column of log.csv).
    rate_div : int, optional
        Record every ``rate_div``-th sample.
    trigger : {"wave", "threshold", "host"}, optional
        Start at the wave's start, when ``thresh_channel`` crosses ``threshold``, or on the
        host's trigger command.
    length : int, optional
        Records to take, then the stream ends; 0: until stopped.
    thresh_channel : str, optional
        Channel of the threshold trigger.
    threshold : float, optional
        Level of the threshold trigger, in the channel's SI unit.
    """
    bad = [c for c in channels if c not in CHANNELS]
    if bad or not channels:
        raise ValueError(f"recorder channels {bad or channels!r}: choose from {', '.join(CHANNELS)}")
    mask = sum(1 << CHANNELS.index(c) for c in set(channels))
    return {"REC_CHANNELS": mask, "REC_RATE_DIV": rate_div,
            "REC_TRIGGER": {"wave": 0, "threshold": 1, "host": 2}[trigger],
            "REC_THRESH_CHANNEL": CHANNELS.index(thresh_channel), "REC_THRESHOLD": threshold,
            "REC_LENGTH": length}
