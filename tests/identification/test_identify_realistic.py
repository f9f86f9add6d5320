"""The round trip on the realistic bench: identification runs of euler_bernoulli through
`piezoctl run --transport inproc --bench realistic` (sensor / charge / current noise and
quantisation, charge-amplifier gain error +0.5 % and drift, HV amplifier 2 kHz bandwidth,
slew limit, gain +0.2 %), `identify` (LS + instrumental variables + fitted amplifier
bandwidth), `design` on the identified plant, `robust` at the 256 corners of the +-10 %
box around the IDENTIFIED plant, and the paper's step on the TRUE plant.

Tolerances:
* combinations: the issue's 5 %. What no estimator can remove are the bench's calibration
  errors, which scale the combinations: 0.5 % (charge gain: k2, phi k1/m) and 0.2 %
  (amplifier gain: L, R, k2, k3/phi); measured max 0.74 % (k2). L, R and k3/phi also within
  2 % (0.2 % calibration + margin): plain least squares on the same runs gives R -3.9 %
  (noise in the regressors), IV with V = u (amplifier lag ignored) R -6.4 %, so the 2 %
  bound fails if either correction is lost.
* held-out fit >= 95 % (issue goal), closed loop within 10 % of the true-plant design
  (issue goal), |u| <= 80 V.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from piezoctl.cli import main

from tests.identification.drives import (
    drive_experiment,
    step_errors_on_the_true_plant,
    true_combinations,
)

DRIVES = {
    # 4 s log chirp 2 -> 200 Hz at 2 V (5 V saturates the 0.5 mm sensor at 29 Hz)
    "fit": ('kind = "chirp"\nsweep = "log"\namplitude = 2.0\nf0 = 2.0\nf1 = 200.0\n'
            'sweep_time = 4.0\n', 4.0),
    "held": ('kind = "multisine"\namplitude = 2.0\nf_min = 1.0\nf_max = 150.0\n'
             'period = 1.0\n', 2.0),
}


def _bench_run(tmp: Path, name: str) -> Path:
    exp = drive_experiment(tmp, name, "euler_bernoulli", *DRIVES[name])
    out = tmp / f"run_{name}"
    assert main(["run", str(exp), "--transport", "inproc", "--bench", "realistic",
                 "--out", str(out), "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> tuple[Path, dict, Path]:
    tmp = tmp_path_factory.mktemp("ident_realistic")
    fit, held = _bench_run(tmp, "fit"), _bench_run(tmp, "held")
    out = tmp / "eb_real.toml"
    assert main(["identify", str(fit), "--validate", str(held), "--out", str(out),
                 "--report", str(tmp / "rep")]) == 0
    return out, json.loads((tmp / "rep" / "identify.json").read_text()), tmp


def test_combinations_within_5_percent_on_the_realistic_bench(identified):
    _, summary, _ = identified
    truth = true_combinations("euler_bernoulli")
    for k, want in truth.items():
        got = summary["combinations"][k]["value"]
        assert got == pytest.approx(want, rel=0.05), k
    for k in ("L", "R", "k3/phi"):
        assert summary["combinations"][k]["value"] == pytest.approx(truth[k], rel=0.02), k
    # the amplifier is found (2 kHz on the bench; the slew limit and the discrete lag make
    # the fitted value differ): finite and within a factor 2
    assert 1000.0 <= summary["amplifier_bandwidth_hz"] <= 4000.0
    assert summary["validation"]["fit_y"] >= 95.0
    # noise, quantisation and device errors: the standard errors stay below the 5 % warning
    assert summary["warnings"] == []


def test_design_from_realistic_identification_is_robust_and_tracks_on_the_true_plant(
        identified):
    out, _, tmp = identified
    ctrl = tmp / "ctrl_real.toml"
    assert main(["design", "--plant", str(out), "--poles", "-40,-200,-1500,-2000",
                 "--out", str(ctrl), "-q"]) == 0
    # every corner of the +-10 % box around the identified plant: exit 0 = all ok
    assert main(["robust", str(ctrl), "--plant", str(out), "--out", str(tmp / "rob"),
                 "-q"]) == 0
    errs = step_errors_on_the_true_plant(ctrl)
    # the criterion is the peak error (the 10 um step itself sets most of it), so
    # the rms error over the run (the transient after the step) is held to 10 % as well
    assert errs["identified"][0] <= 1.10 * errs["true"][0]
    assert errs["identified"][1] == pytest.approx(errs["true"][1], rel=0.10)
