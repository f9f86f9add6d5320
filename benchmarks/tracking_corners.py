"""Tracking at every corner of the +-10 % box, through the bench and the observer.

``python benchmarks/tracking_corners.py EXPERIMENT [--bench realistic] [--rel 0.1]``: the
experiment's reference (a sine) on each of the 2^8 corners of ``piezoctl robust`` (mode 1's
m, g, k, k1, L, R, k2, k3 at 1 +- rel; the higher modes as the plant's), run as
``piezoctl run --transport inproc --bench B`` runs it (the C batch loop with the emulated
devices and the experiment's observer, lockstep; the nominal run is checked against it to
the bit by tests/design/test_residual_modes.py), the error = peak |r - y_measured| over the
last period of the reference / its amplitude. Prints the nominal, the worst and the median
corner. ``piezoctl robust --bench`` checks the stability of the same corners on a step; it
takes no reference (its --set is refused with --bench).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np


def corner_errors(experiment: str, bench: str = "realistic", rel: float = 0.1,
                  only_nominal: bool = False, observer: str | None = None,
                  frequency: float | None = None) -> tuple[float, list[tuple[dict, float]]]:
    """The nominal and every corner's last-period peak error (fraction of the amplitude).

    Parameters
    ----------
    experiment : str
        A tracking experiment (sine reference, ``observer`` named in the file).
    bench : str, optional
        The emulated devices (``--bench``).
    rel : float, optional
        Half-width of the box.
    only_nominal : bool, optional
        Run the nominal plant only.
    observer : str, optional
        Instead of the experiment's (``--observer``).
    frequency : float, optional
        Instead of the reference's (``--set reference.frequency=``).

    Returns
    -------
    nominal : float
    corners : list of (factors, error)
    """
    from piezoctl.analysis.robust import box_corners
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.disturbance import NoDisturbance
    from piezoctl_emulator.options import device_config
    from piezoctl_emulator.presets import load_plant

    over: dict = {}
    if observer is not None:
        over["experiment.observer"] = observer
    if frequency is not None:
        over["reference.frequency"] = frequency
    exp = Experiment.load(experiment, over)
    Ts = 1.0 / exp.rate_hz
    dev = device_config(bench, None)
    nominal, hyst = load_plant(exp.plant)
    n = exp.n_steps
    r = reference_series(exp.reference, n, Ts)
    f_m = disturbance_series(NoDisturbance(), n, Ts)  # the experiments have none
    ctrl = load_controller(exp.controller, Ts)
    obs = load_observer(exp.observer, Ts)
    amp = float(exp.reference.amplitude)
    period = int(round(1.0 / (float(exp.reference.frequency) * Ts)))

    def one(params) -> float:
        ctrl.reset()
        if hasattr(ctrl, "set_reference"):
            ctrl.set_reference(exp.reference)
        obs.reset()
        run = run_batch(ctrl, obs, params, hyst.copy() if hyst else None, Ts=Ts, n=n,
                        substeps=exp.substeps, x0=exp.x0, r=r, f_m=f_m, timing=False,
                        command_delay=0, devices=dev)
        e = (r - run.meas[:, 0])[n - period:]  # the measured tip, as the run logs y
        return float(np.max(np.abs(e)) / amp) if np.all(np.isfinite(e)) else math.inf

    nom = one(nominal)
    if only_nominal:
        return nom, []
    out = []
    for factors in box_corners(rel):
        params = replace(nominal, **{p: getattr(nominal, p) * f for p, f in factors.items()})
        out.append((factors, one(params)))
    return nom, out


def exp_note(a: argparse.Namespace) -> str:
    """The options a line was measured with."""
    return (f"bench {a.bench}, observer {a.observer or 'as the experiment'}, "
            f"frequency {a.frequency or 'as the experiment'}")


def main() -> None:
    """Print the nominal, worst and median corner of an experiment."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment")
    ap.add_argument("--bench", default="realistic")
    ap.add_argument("--rel", type=float, default=0.1)
    ap.add_argument("--observer", default=None)
    ap.add_argument("--frequency", type=float, default=None)
    a = ap.parse_args()
    nom, rows = corner_errors(a.experiment, a.bench, a.rel, observer=a.observer,
                              frequency=a.frequency)
    errs = np.array([e for _, e in rows])
    w = int(np.argmax(errs))
    worst = " ".join(f"{k}{'+' if f > 1 else '-'}" for k, f in rows[w][0].items())
    print(f"{a.experiment} ({exp_note(a)}): nominal {100 * nom:.3f} %, {len(rows)} corners: worst "
          f"{100 * errs[w]:.3f} % ({worst}), median {100 * np.median(errs):.3f} %, "
          f"best {100 * errs.min():.3f} %")


if __name__ == "__main__":
    main()
