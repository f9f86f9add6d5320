"""The ``--live`` viewer's frame rate: the redraw of before (the whole figure, every kept
point, autoscaled, ``savefig``) against the blitted redraw (piezoctl.logs.live_view) on the
same data, in one run, for FILE.png (Agg) and the window (TkAgg, under Xvfb when there is
no display): frames per second and CPU time per frame. Then what the viewer process
achieves during ``piezoctl run --transport inproc --live ...`` (its FILE.png.json /
live.json). The load average is printed with the figures: the machine's load moves every
figure, the ratios less. Not a test: ``python benchmarks/bench_live.py [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from piezoctl.engines.sim import simulate
from piezoctl.logs.live import KEEP_POINTS, MAX_POINTS, _thin
from piezoctl_core.experiment import Experiment


def frames_of_a_run(n_frames: int) -> list[np.ndarray]:
    """What the viewer holds at each of ``n_frames`` frames of the 5 s paper run: the
    run in 50 ms blocks (the recorder's), each thinned to MAX_POINTS rows, the last
    KEEP_POINTS rows kept -- as in piezoctl.logs.live."""
    log = simulate(Experiment.load("paper_step_disturbance"), engine="c").log
    rows = np.column_stack([log["t"], log["r"], log["y"], log["u"]])
    per = int(round(0.05 / float(log["t"][1] - log["t"][0])))
    kept = np.zeros((0, 4))
    out = []
    for k in range(0, rows.shape[0], per):
        kept = np.vstack([kept, _thin(rows[k:k + per], MAX_POINTS)])[-KEEP_POINTS:]
        out.append(kept)
    step = max(1, len(out) // n_frames)
    return out[::step][:n_frames]


class OldView:
    """The viewer's figure as it was before blitting (piezoctl.logs.live._View at ca7d39c):
    every frame sets every kept point, autoscales both axes and draws the whole figure
    (window: ``draw_idle`` + ``flush_events``; FILE.png: ``savefig`` at 60 dpi)."""

    def __init__(self, mode: str, u_limit: float = 80.0) -> None:
        import matplotlib

        self.file = Path(mode) if mode.endswith(".png") else None
        matplotlib.use("Agg" if self.file else "TkAgg", force=True)
        import matplotlib.pyplot as plt

        if self.file is None:
            plt.ion()
        self.plt = plt
        self.fig, (self.ay, self.au) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        (self.lr,) = self.ay.plot([], [], "k-", lw=1, label="reference r")
        (self.ly,) = self.ay.plot([], [], "C0-", lw=1, label="tip y")
        (self.lu,) = self.au.plot([], [], "C1-", lw=1, label="u")
        self.ay.legend(loc="upper right", fontsize=8)
        for a in (self.ay, self.au):
            a.grid(True, alpha=0.3)
        self.u_limit = u_limit
        self.fig.tight_layout()
        if self.file is None:
            plt.show(block=False)

    def draw(self, pts: np.ndarray, status: str) -> None:
        t, r, y, u = pts[:, 0], pts[:, 1] * 1e6, pts[:, 2] * 1e6, pts[:, 3]
        self.lr.set_data(t, r)
        self.ly.set_data(t, y)
        self.lu.set_data(t, u)
        for a in (self.ay, self.au):
            a.relim()
            a.autoscale_view()
        peak = float(np.max(np.abs(u))) if u.size else 0.0
        if peak >= 0.5 * self.u_limit:
            self.au.set_ylim(min(-self.u_limit, np.min(u)) * 1.05,
                             max(self.u_limit, np.max(u)) * 1.05)
        self.fig.suptitle(f"bench\n{status}", fontsize=10)
        if self.file is not None:
            self.fig.savefig(self.file, dpi=60)
        else:
            self.fig.canvas.draw_idle()
            self.fig.canvas.flush_events()

    def close(self) -> None:
        self.plt.close(self.fig)


def frame_rate(view, frames: list[np.ndarray]) -> tuple[float, float]:
    """Frames per second of wall time of ``view.draw`` over ``frames`` (after one warm-up
    frame), and the CPU time of this process per frame [ms] (what a starved viewer
    process needs: its rate is its CPU share / this; Xvfb's own work is not in it)."""
    view.draw(frames[0], "warm-up")
    t0, c0 = time.perf_counter(), time.process_time()
    for i, pts in enumerate(frames):
        view.draw(pts, f"t {pts[-1, 0]:.2f} s · frame {i}")
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    view.close()
    return len(frames) / dt, 1e3 * dc / len(frames)


def compare(mode: str, frames: list[np.ndarray]) -> dict[str, float]:
    """Old full redraw vs blitted redraw (and the full redraw of the new view) in ``mode``."""
    from piezoctl.logs.live_view import LiveView

    out: dict[str, float] = {}
    out["old"], out["old_cpu_ms"] = frame_rate(OldView(mode), frames)
    out["new_full"], out["new_full_cpu_ms"] = frame_rate(LiveView(mode, "bench", blit=False),
                                                         frames)
    v = LiveView(mode, "bench", t_span=5.0)  # as sim / run: the duration is known
    out["new_blit"], out["new_blit_cpu_ms"] = frame_rate(v, frames)
    out["new_blit_full_redraws"] = v.static_draws
    return out


def start_xvfb() -> tuple[subprocess.Popen | None, str | None]:
    """A display: the one we have, else an Xvfb of our own (None when neither)."""
    if os.environ.get("DISPLAY"):
        return None, os.environ["DISPLAY"]
    if shutil.which("Xvfb") is None:
        return None, None
    disp = f":{90 + os.getpid() % 100}"
    proc = subprocess.Popen(["Xvfb", disp, "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sock = Path(f"/tmp/.X11-unix/X{disp[1:]}")
    for _ in range(100):
        if sock.exists():
            break
        time.sleep(0.05)
    os.environ["DISPLAY"] = disp
    return proc, disp


def live_run(mode: str, duration: float, d: Path) -> dict:
    """``piezoctl run --transport inproc --live MODE`` (lockstep: the loop as fast as it
    goes, about 1.5x real time here): the viewer's own statistics (FILE.png.json, or
    live.json for the window)."""
    png = d / "live.png"
    spec = str(png) if mode == "file" else "window"
    out = d / f"run_{mode}"
    cmd = [str(Path(sys.executable).with_name("piezoctl")), "run", "paper_step_disturbance", "--transport",
           "inproc", "--duration", str(duration), "--out", str(out),
           "--live", spec, "--watchdog-ms", "1000", "-q"]
    # the exit code is the run's (a loaded machine can miss the real-time deadlines)
    subprocess.run(cmd, check=False, stdout=subprocess.DEVNULL)
    return json.loads((Path(str(png) + ".json") if mode == "file"
                       else out / "live.json").read_text())


def fed_viewer(mode: str, d: Path, seconds: float = 5.0) -> dict:
    """The viewer process fed as the recorder feeds it (a block every 50 ms: the paper run
    at real speed) by a feeder that sleeps in between -- as a loop that leaves the CPU
    (the C loop on a lab PC sleeps between periods): its own statistics."""
    from piezoctl.logs.live import LiveFeed

    log = simulate(Experiment.load("paper_step_disturbance"), engine="c").log
    n = log["t"].size
    full = np.zeros((n, 16))
    for i, c in enumerate(("t", "r", "y", "u")):
        full[:, i] = log[c]
    full[:, 14] = log["t"]  # wall time = run time (real speed)
    png = d / "fed.png"
    stats = d / "fed.json"
    feed = LiveFeed(str(png) if mode == "file" else "window", 1e-4, "bench", stats=stats,
                    quiet=True, duration=seconds)
    per = 500
    t0 = time.monotonic()
    for k in range(0, min(n, int(seconds * 1e4)), per):
        feed(full[k:k + per])
        time.sleep(max(0.0, t0 + (k + per) * 1e-4 - time.monotonic()))
    feed.close()
    return json.loads((Path(str(png) + ".json") if mode == "file" else stats).read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames, a shorter run")
    a = ap.parse_args()
    n = 20 if a.quick else 60
    frames = frames_of_a_run(n)
    print(f"load average {os.getloadavg()[0]:.2f}; {len(frames)} frames of the paper run "
          f"(up to {max(f.shape[0] for f in frames)} kept rows)")
    xvfb, disp = start_xvfb()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            res = {"file": compare(str(d / "bench.png"), frames)}
            if disp is not None:
                res["window"] = compare("window", frames)
            for mode, r in res.items():
                print(f"{mode:>6s}: old {r['old']:5.1f} frames/s ({r['old_cpu_ms']:5.1f} ms CPU"
                      f" a frame), new full redraw {r['new_full']:5.1f} "
                      f"({r['new_full_cpu_ms']:5.1f} ms), blitted {r['new_blit']:5.1f} "
                      f"({r['new_blit_cpu_ms']:5.1f} ms; {r['new_blit_full_redraws']} full "
                      f"redraws in {len(frames) + 1} frames): blitted/old = "
                      f"{r['new_blit'] / r['old']:.1f}x frames/s, "
                      f"{r['old_cpu_ms'] / r['new_blit_cpu_ms']:.1f}x less CPU")
            dur = 2.0 if a.quick else 5.0
            for mode in ("file", "window") if disp is not None else ("file",):
                s = fed_viewer(mode, d, dur)
                print(f"viewer fed at real speed ({mode}, {dur:g} s, load "
                      f"{os.getloadavg()[0]:.2f}): {s['frames']} frames at "
                      f"{s['update_rate_hz'] or 0:.1f} Hz, {s['full_redraws']} full redraws, "
                      f"last t {s['last_t']} s, {s['draw_cpu_ms']:.0f} ms CPU a frame")
            for mode in ("file", "window") if disp is not None else ("file",):
                s = live_run(mode, dur, d)
                print(f"run --live {mode} ({dur:g} s run, load {os.getloadavg()[0]:.2f}): "
                      f"{s['frames']} frames at {s['update_rate_hz'] or 0:.1f} Hz, "
                      f"{s['full_redraws']} full redraws, last t {s['last_t']} s; drawing "
                      f"{s['draw_cpu_ms']:.0f} ms CPU a frame (a whole core: "
                      f"{1e3 / s['draw_cpu_ms']:.0f} Hz); viewer CPU {s['viewer_cpu_s']:.2f} s"
                      f" in all (start-up included)")
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)
    if disp is None:
        print("window: no display and no Xvfb: not measured")


if __name__ == "__main__":
    main()
