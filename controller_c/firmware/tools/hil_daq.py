#!/usr/bin/env python3
"""``make hil-daq``: the host C loop against the DAQ firmware in QEMU, the emulator's
front-end bridge as the analog world.

    piezoctl run EXP --transport serial:socket://...   (host: observer + ICSMC, C loop)
        <-> piezoctl_daq.elf in QEMU mps2-an386 -icount shift=0 (UART0, TCP nodelay)
        <-> python -m piezoctl_emulator.frontend_bridge EXP (UART1: plant, devices,
            16-bit ADC codes, 16-bit DAC codes)

Deterministic: the bridge is the sample clock and waits for the DAC code of each sample,
the DAQ waits for the host's VoltageCommand of that sample (docs/firmware.md "DAQ"), so
the run depends on the message stream only, never on the wall clock or the machine's
load: the same run twice gives the same log.csv (the wall-time columns t_wall, latency
aside) and the same bridge trace, bit for bit.

Writes ``OUT/{log.csv,metrics.json,plot.png}`` (the host's, from ``piezoctl run``),
``OUT/bridge.csv`` (k, DAC code, status, volts, F_m, true tip per sample) and
``OUT/compare.json``: peak |u|, the largest deviation |r - y| after the disturbance and
the 10-90 % rise time of the reference step, for this run and for the same experiment
through ``piezoctl run --transport inproc`` (the emulator in-process, ideal devices:
``inproc``; and with its sensors quantised to this front end's LSBs: ``inproc_adc``),
with the relative differences, and the DAQ's own counters (DAQ_SAMPLES,
DAQ_LATE_COMMANDS) read over the link after the run.

Fails (exit 1, one line on stderr) on a missed sample (the bridge's command timeout, a
host log with a gap or fewer rows, a late command counted by the DAQ) or a run over
``--time-limit`` seconds of wall time. Usage:

    hil_daq.py [EXPERIMENT] [--out DIR] [--duration S] [--elf ELF] [--time-limit S]
               [--no-compare]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fwrun  # noqa: E402

#: ADC and DAC of the DAQ image on mps2-an386 (Makefile: FE_BITS 16, DAQ_DAC_BITS 16).
ADC_BITS = 16
DAC_BITS = 16
#: The front end's full scales (board/frontend.h FE_*_FS): its LSBs at ADC_BITS are the
#: resolutions of the quantised in-process run.
FULL_SCALES = {"sensor_resolution_m": 25.6e-6, "charge_resolution_c": 10.24e-6,
               "current_resolution_a": 102.4e-6}
#: Columns of log.csv that hold wall-clock time (not part of the bit-identical claim).
WALL_COLUMNS = ("t_wall", "latency")
#: Exit codes of a completed ``piezoctl run`` (the verdict on the law's log: ok, unstable,
#: saturated, not settled, noisy, out of range); anything else (link, sensor, device fault,
#: degraded = missed samples) fails the run.
VERDICT_EXITS = (0, 6, 7, 8, 10, 11)


def piezoctl_cmd() -> list[str]:
    """The ``piezoctl`` command of this interpreter's environment."""
    exe = Path(sys.executable).with_name("piezoctl")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "piezoctl.cli"]


def read_log(path: Path) -> dict[str, list[float]]:
    """log.csv as columns of floats."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    return {h: [float(r[i]) for r in body] for i, h in enumerate(head)}


def figures(log: dict[str, list[float]], step_t0: float, step_amp: float,
            dist_t0: float | None) -> dict[str, float]:
    """The paper run's figures from a log.

    Parameters
    ----------
    log : dict
        Columns t, r, y, u.
    step_t0, step_amp : float
        The reference step's time [s] and amplitude [m].
    dist_t0 : float or None
        The disturbance step's time [s] (None: no disturbance in the run).

    Returns
    -------
    dict
        ``peak_abs_u_V``; ``rise_10_90_s`` (first crossings of 10 % and 90 % of the step by
        y, linearly interpolated between samples); ``deviation_after_disturbance_m``
        (max |r - y| from the disturbance to the end).
    """
    t, r, y, u = log["t"], log["r"], log["y"], log["u"]
    out = {"peak_abs_u_V": max(abs(v) for v in u)}

    def crossing(level: float) -> float:
        for i in range(1, len(t)):
            if t[i - 1] >= step_t0 and y[i - 1] < level <= y[i]:
                return t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])
        return math.nan

    out["rise_10_90_s"] = crossing(0.9 * step_amp) - crossing(0.1 * step_amp)
    if dist_t0 is not None:
        out["deviation_after_disturbance_m"] = max(
            (abs(ri - yi) for ti, ri, yi in zip(t, r, y, strict=True) if ti >= dist_t0),
            default=math.nan)
    return out


def wait_listening(port: int, timeout: float) -> None:
    """Wait until 127.0.0.1:port is in LISTEN state (/proc/net/tcp): QEMU's host UART,
    probed without connecting (a connection would be QEMU's one client)."""
    deadline = time.monotonic() + timeout
    want = f":{port:04X}"
    while time.monotonic() < deadline:
        try:
            for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
                f = line.split()
                if f[1].endswith(want) and f[3] == "0A":
                    return
        except OSError:
            time.sleep(0.5)  # no /proc: give QEMU a moment
            return
        time.sleep(0.05)
    raise RuntimeError(f"QEMU's host UART 127.0.0.1:{port} is not listening")


def read_daq_params(port: int, names: tuple[str, ...], timeout: float = 20.0) -> dict[str, float]:
    """ParamGet of the DAQ's parameters over a new connection to QEMU's host UART (QEMU
    listens again once the host has closed its connection)."""
    from piezoctl_core.protocol import FrameDecoder, decode_message, encode_message, load_protocol

    proto = load_protocol()
    pid = {p.name: p.id for p in proto.params}
    got: dict[str, float] = {}
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for i, n in enumerate(names):
            s.sendall(encode_message("ParamGet", {"target": proto.nodes["daq"],
                                                  "param": pid[n]}, 0xD000 + i, proto))
        dec = FrameDecoder(proto)
        deadline = time.monotonic() + timeout
        while len(got) < len(names) and time.monotonic() < deadline:
            try:
                data = s.recv(4096)
            except TimeoutError:
                break
            if not data:
                break
            for fr in dec.feed(data):
                msg, fields = decode_message(fr, proto)
                if msg.name == "ParamValue":
                    for n in names:
                        if int(fields["param"]) == pid[n]:
                            got[n] = float(fields["value"])
    missing = [n for n in names if n not in got]
    if missing:
        raise RuntimeError(f"the DAQ did not answer ParamGet {', '.join(missing)}")
    return got


def experiment_file(src: Path, duration: float | None, tmp: Path) -> Path:
    """The experiment, shortened to ``duration`` seconds when given (a copy in tmp)."""
    if duration is None:
        return src
    text = re.sub(r"(?m)^duration\s*=\s*[0-9.eE+-]+", f"duration = {duration!r}",
                  src.read_text())
    dst = tmp / src.name
    dst.write_text(text)
    return dst


def run_qemu(elf: Path, exp_file: Path, n: int, out: Path, time_limit: float,
             dac_bits: int = DAC_BITS) -> dict:
    """One hil-daq run; returns what it saw (raises RuntimeError with one line on failure)."""
    out.mkdir(parents=True, exist_ok=True)
    trace = out / "bridge.csv"
    with fwrun.QemuServo(elf, timeout_s=time_limit, icount=True, host_link="tcp") as q:
        bridge = subprocess.Popen(
            [sys.executable, "-m", "piezoctl_emulator.frontend_bridge", str(exp_file),
             "--connect", f"127.0.0.1:{q.fe_port}", "--timeout", "60",
             "--adc-bits", str(ADC_BITS), "--dac-bits", str(dac_bits),
             "--max-samples", str(n), "--trace", str(trace)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **fwrun.popen_kwargs())
        q.bridge = bridge
        wait_listening(q.host_port, 30.0)
        host = subprocess.run(
            [*piezoctl_cmd(), "run", str(exp_file), "--transport", f"serial:{q.url}",
             "--out", str(out), "--quiet", "--link-timeout", "30", "--bench",
             f"DAQ firmware in QEMU mps2-an386, emulator front-end bridge ({ADC_BITS}-bit ADC, "
             f"{dac_bits}-bit DAC, ideal devices)"],
            capture_output=True, text=True, timeout=time_limit, **fwrun.popen_kwargs())
        code, bout, berr = q.bridge_result(120)
        if host.returncode not in VERDICT_EXITS:
            raise RuntimeError(f"piezoctl run exit {host.returncode}: "
                               f"{(host.stderr.strip() or host.stdout.strip())[-400:]}")
        if code != 0:
            raise RuntimeError(f"front-end bridge exit {code} (a missed sample?): "
                               f"{(berr.strip() or bout.strip())[-400:]}")
        daq = read_daq_params(q.host_port, ("DAQ_SAMPLES", "DAQ_LATE_COMMANDS"))
    return {"host": host.stdout, "host_exit": host.returncode, "bridge": bout.strip(),
            "daq": daq}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("experiment", nargs="?",
                    default=str(fwrun.REPO / "config/experiments/paper_step_disturbance.toml"))
    ap.add_argument("--out", default=str(fwrun.REPO / "runs/hil_daq"))
    ap.add_argument("--duration", type=float, default=None, help="shorten the experiment")
    ap.add_argument("--elf", default=None, help="a built piezoctl_daq.elf (default: build one)")
    ap.add_argument("--time-limit", type=float, default=1800.0)
    ap.add_argument("--no-compare", action="store_true", help="skip the in-process run")
    ap.add_argument("--dac-bits", type=int, default=DAC_BITS,
                    help="the DAC bits of --elf (make DAQ_DAC_BITS=, default 16)")
    a = ap.parse_args(argv)
    t_start = time.monotonic()

    from piezoctl_core.experiment import Experiment

    tmp = Path(tempfile.mkdtemp(prefix="hil_daq_"))
    exp_file = experiment_file(Path(a.experiment), a.duration, tmp)
    exp = Experiment.load(str(exp_file))
    n = int(exp.n_steps)
    out = Path(a.out)
    if a.elf:
        elf = Path(a.elf)
    else:
        build = tmp / "build"
        fwrun.make(build, f"RATE_HZ={int(exp.rate_hz)}", str(build / "piezoctl_daq.elf"))
        elf = build / "piezoctl_daq.elf"
    print(f"hil-daq: {exp.name}, {n} samples at {exp.rate_hz:g} Hz: host C loop <-> "
          f"{elf.name} (QEMU mps2-an386, -icount shift=0) <-> front-end bridge", flush=True)
    try:
        seen = run_qemu(elf, exp_file, n, out, a.time_limit, a.dac_bits)
        log = read_log(out / "log.csv")
        rows = len(log["t"])
        ks = [round(t * exp.rate_hz) for t in log["t"]]
        if rows != n or ks != list(range(n)):
            raise RuntimeError(f"host log has {rows} rows of {n} (or a gap): a missed sample")
        daq = seen["daq"]
        if int(daq["DAQ_LATE_COMMANDS"]) != 0 or int(daq["DAQ_SAMPLES"]) != n:
            raise RuntimeError(f"the DAQ counted {int(daq['DAQ_SAMPLES'])} samples of {n}, "
                               f"{int(daq['DAQ_LATE_COMMANDS'])} late commands")
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        print(f"hil-daq: error: {exc}", file=sys.stderr)
        return 1
    wall = time.monotonic() - t_start
    print(f"  {seen['bridge']}")
    print(f"  host: {n} samples, gap-free; DAQ: {int(daq['DAQ_SAMPLES'])} samples, "
          f"{int(daq['DAQ_LATE_COMMANDS'])} late commands; wall {wall:.0f} s")
    ref, dist = exp.reference, exp.disturbance
    step_t0, step_amp = float(ref.t0), float(ref.amplitude)
    dist_t0 = float(dist["t0"]) if dist.get("kind") == "step" and \
        float(dist.get("t0", math.inf)) < exp.duration else None
    cmp: dict = {"samples": n, "rate_hz": exp.rate_hz, "wall_s": wall, "daq": daq,
                 "host_exit": seen["host_exit"],
                 "adc_bits": ADC_BITS, "dac_bits": a.dac_bits,
                 "qemu": figures(log, step_t0, step_amp, dist_t0)}
    if not a.no_compare:
        # the paper's in-process run (ideal devices), and the same with the sensors quantised
        # to this front end's LSBs (the ADC's share of the difference, stated)
        qbench = tmp / "bench_adc.toml"
        qbench.write_text("[bench]\n" + "".join(
            f"{k} = {fs / 2 ** (ADC_BITS - 1)!r}\n" for k, fs in FULL_SCALES.items()))
        for key, extra in (("inproc", []), ("inproc_adc", ["--bench", str(qbench)])):
            ip = tmp / key
            res = subprocess.run([*piezoctl_cmd(), "run", str(exp_file), "--transport",
                                  "inproc", "--out", str(ip), "--quiet", *extra],
                                 capture_output=True, text=True)
            if res.returncode not in VERDICT_EXITS:
                print(f"hil-daq: error: in-process run exit {res.returncode}: "
                      f"{res.stderr.strip()[-300:]}", file=sys.stderr)
                return 1
            cmp[f"{key}_exit"] = res.returncode
            cmp[key] = figures(read_log(ip / "log.csv"), step_t0, step_amp, dist_t0)
            cmp[f"rel_diff_{key}" if key != "inproc" else "rel_diff"] = {
                k: abs(cmp["qemu"][k] - v) / abs(v) if v else math.nan
                for k, v in cmp[key].items()}
        cmp["inproc_adc_bench"] = {k: fs / 2 ** (ADC_BITS - 1) for k, fs in FULL_SCALES.items()}
        for k, v in cmp["qemu"].items():
            print(f"  {k}: QEMU {v:.6g}, inproc {cmp['inproc'][k]:.6g} "
                  f"({cmp['rel_diff'][k]:.3%}); inproc with the {ADC_BITS}-bit sensor LSBs "
                  f"{cmp['inproc_adc'][k]:.6g} ({cmp['rel_diff_inproc_adc'][k]:.3%})")
    (out / "compare.json").write_text(json.dumps(cmp, indent=2) + "\n")
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["hil_daq"] = cmp
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    if wall > a.time_limit:
        print(f"hil-daq: error: {wall:.0f} s > time limit {a.time_limit:g} s", file=sys.stderr)
        return 1
    print(f"  log: {out / 'log.csv'}\n  metrics: {out / 'metrics.json'}\n"
          f"  plot: {out / 'plot.png'}\n  compare: {out / 'compare.json'}")
    return 0


def script(argv: list[str] | None = None) -> int:
    """``main`` as ``make hil-daq`` runs it: SIGTERM / SIGHUP / SIGINT end the run, QEMU and
    the bridge (their ``timeout`` wrapper and the bridge die with this process)."""
    fwrun.popen_kwargs()
    fwrun.die_with_parent()

    def stop(signum: int, _frame) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(s, stop)
    try:
        return main(argv)
    except KeyboardInterrupt as exc:
        print(f"hil-daq: stopped ({exc}): QEMU and the bridge ended", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(script())
