"""``make hil-servo``: the loop closed on the target in QEMU, the emulator as its front end.

Builds the firmware (mps2-an386, RATE_HZ = the experiment's), boots QEMU with UART0 = host
link and UART1 = the emulated analog front end (``piezoctl_emulator.frontend_bridge``, its
own process: plant + devices + ADC/DAC, the sample clock), and runs the experiment with
``piezoctl.engines.target.run_on_target``: the host only configures (read back) and records. Writes
``OUT/{log.csv,metrics.json,plot.png}`` plus ``OUT/compare.json``: the log against the
in-process float32 twin with the same device models (``piezoctl.engines.servo_reference``).

Fails (exit 1, one line on stderr) if the target misses a sample (no command for a sample
within 120 s: the bridge is the clock, so that is a liveness bound, not a deadline), the
recorder sequence has a gap, the whole run exceeds ``--time-limit`` or the log is outside
the derived bound. A host job (it runs the host's ``run_on_target``), so it lives in the
host and uses the firmware's tools (``fwrun``: the build, QEMU, the bridge) as tools; the
firmware's tools import ``piezoctl_core`` only. Usage:

    python -m piezoctl.engines.hil_servo [EXPERIMENT] [--out DIR] [--time-limit S]
        [--duration S] [--no-compare]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import signal
import sys
import tempfile
import time
from pathlib import Path

from piezoctl.exitcodes import EXIT_HANGUP, EXIT_INTERRUPT, EXIT_TERMINATED
from piezoctl.signals import StopSignal

#: The firmware's tools (``fwrun``) in the repository this module runs from.
FW_TOOLS = Path(__file__).resolve().parents[4] / "controller_c" / "firmware" / "tools"
sys.path.insert(0, str(FW_TOOLS))
import fwrun  # noqa: E402

#: Sensor noise of the emulated devices (the observer design's figures, docs/firmware.md);
#: the ADC then quantises (board/frontend.h). Seeded: every run draws the same noise.
LIVENESS_S = 120.0
BENCH = {"seed": 1, "sensor_noise_m": 1e-9, "charge_noise_c": 1e-10, "current_noise_a": 1e-6}


def bound() -> dict[str, float]:
    """The tolerance of target vs twin (docs/firmware.md "Servo: accuracy").

    Both run the same C (observer, ICSMC) in IEEE float32 without contraction, the same
    front-end arithmetic ((code - mid) * lsb: one rounded multiply) and the same DAC rule,
    on the same codes: each sample is bit-identical as long as every input is, so the
    bound is 0 while newlib's and glibc's sinf/floorf are not involved (the step wave uses
    neither). A single DAC code different would show as 1 LSB = 39 mV in u; we assert 0.
    """
    return {"u_V": 0.0, "y_m": 0.0}


def main(argv: list[str] | None = None) -> int:
    """Build, boot, run the experiment on the target and compare it with the twin.

    Parameters
    ----------
    argv : list of str, optional
        The command line (default ``sys.argv[1:]``); see the module's usage.

    Returns
    -------
    int
        0 when the run is gap-free, within the bound and the time limit; 1 otherwise.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", nargs="?",
                    default=str(fwrun.REPO / "config/experiments/paper_step_disturbance.toml"))
    ap.add_argument("--out", default=str(fwrun.REPO / "runs/hil_servo"))
    ap.add_argument("--time-limit", type=float, default=900.0)
    ap.add_argument("--duration", type=float, default=None, help="shorten the experiment")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="override an experiment value (as target run: "
                    "e.g. learning.table=DIR to start from a saved table)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()

    from piezoctl_core.experiment import Experiment
    from piezoctl_core.overrides import parse_overrides

    from piezoctl.engines.target import TargetError, open_target, run_on_target

    exp = Experiment.load(a.experiment, parse_overrides(a.overrides))
    observer = exp.observer or "paper_kalman"  # [experiment] observer, as sim / run take it
    exp_file = Path(exp.source)
    tmp = Path(tempfile.mkdtemp(prefix="hil_servo_"))
    if a.duration is not None:
        exp = dataclasses.replace(exp, duration=a.duration)
        text = re.sub(r"(?m)^duration\s*=\s*[0-9.eE+-]+", f"duration = {a.duration!r}",
                      exp_file.read_text())
        exp_file = tmp / exp_file.name
        exp_file.write_text(text)
    out = Path(a.out)
    build = tmp / "build"
    fwrun.make(build, f"RATE_HZ={int(exp.rate_hz)}")
    elf = build / "piezoctl_fw.elf"
    print(f"hil-servo: {exp.name}, {exp.n_steps} samples at {exp.rate_hz:g} Hz, loop on the "
          "target (QEMU mps2-an386), front end = emulator bridge", flush=True)
    with fwrun.QemuServo(elf, timeout_s=a.time_limit) as q:
        # The bridge is the sample clock, so these waits are liveness bounds only: they must
        # outlast any stall of a loaded machine (a 10 s bound failed at load 17).
        q.start_bridge(str(exp_file), bench=json.dumps(BENCH), trace=tmp / "bridge.csv",
                       timeout=LIVENESS_S)
        try:
            tg = open_target(q.host_url(), timeout=30.0, connect_timeout=30.0)
            res = run_on_target(exp, tg, out, progress=True, observer=observer,
                                record_timeout=max(LIVENESS_S + 30.0, a.time_limit / 10))
            tg.close()
        except (TargetError, OSError, ValueError) as exc:
            code, bout, berr = q.bridge_result(10)
            print(f"hil-servo: error: {exc}; bridge: {berr.strip() or bout.strip()}",
                  file=sys.stderr)
            return 1
        code, bout, berr = q.bridge_result(60)
    print(bout.strip())
    if code != 0 or "stopped by the firmware" not in bout:
        print(f"hil-servo: error: front-end bridge exit {code}: {berr.strip() or bout.strip()}",
              file=sys.stderr)
        return 1
    wall = time.monotonic() - t_start
    m = res.metrics
    print(f"  {m['records']} records, gap-free, dropped {m['recorder_dropped']}; "
          f"wall {wall:.0f} s")
    print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, TV(u) = {m['total_variation_u_V']:.1f} V, "
          f"error rms {m['rms_error_m'] * 1e6:.4f} um, final {m['final_error_m'] * 1e9:.2f} nm")
    if not a.no_compare:
        from piezoctl.engines.servo_reference import twin_deviation

        dev = twin_deviation(exp, BENCH, res.log, observer=observer,
                             learning=res.metrics.get("learning"))
        du, dy = dev["max_abs_du_V"], dev["max_abs_dy_m"]
        b = bound()
        cmp = {"max_abs_du_V": du, "max_abs_dy_m": dy, "bound": b, "samples": exp.n_steps,
               "wall_s": wall}
        (out / "compare.json").write_text(json.dumps(cmp, indent=2) + "\n")
        print(f"  vs in-process float32 twin: max |du| = {du:.3g} V, max |dy| = {dy:.3g} m "
              f"(bound {b['u_V']:g} V, {b['y_m']:g} m)")
        if du > b["u_V"] or dy > b["y_m"]:
            print("hil-servo: error: the target's log is outside the bound", file=sys.stderr)
            return 1
    if wall > a.time_limit:
        print(f"hil-servo: error: {wall:.0f} s > time limit {a.time_limit:g} s", file=sys.stderr)
        return 1
    print(f"  log: {out / 'log.csv'}\n  metrics: {out / 'metrics.json'}\n  plot: {out / 'plot.png'}")
    return 0


def _on_signal(signum: int, _frame) -> None:
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):  # one unwind; cleanup is bounded
        signal.signal(s, signal.SIG_IGN)
    # unwinds like Ctrl-C: the target is stopped with the ramp by run_on_target, QEMU and
    # the bridge are ended by QemuServo's exit
    raise StopSignal(signum)


def script(argv: list[str] | None = None) -> int:
    """``main`` as ``make hil-servo`` runs it: SIGTERM, SIGHUP and SIGINT (also when started
    with SIGINT ignored, as a background job) stop the run like Ctrl-C, and this process
    gets SIGTERM when its parent (make's shell) ends, so killing make ends the run, QEMU
    and the bridge. Exit 143 / 129 / 130."""
    fwrun.popen_kwargs()  # resolves prctl
    fwrun.die_with_parent()
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(s, _on_signal)
    try:
        return main(argv)
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"hil-servo: stopped by {signal.Signals(signum).name}: target ramped to 0 V, "
              "QEMU and the bridge ended", file=sys.stderr)
        return {signal.SIGTERM: EXIT_TERMINATED, signal.SIGHUP: EXIT_HANGUP}.get(
            signum, EXIT_INTERRUPT)


if __name__ == "__main__":
    sys.exit(script())
