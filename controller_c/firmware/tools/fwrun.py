"""Build and boot the piezoctl firmware in QEMU; parse the self-test output.

Shared by tests/firmware/test_firmware_qemu.py and benchmarks/firmware_budget.py.
Standard library only (the protocol client is piezoctl.engines.remote; the host comparison lives in
the tests). ``make`` is run with PYTHON = this interpreter, which must import piezoctl
(the Makefile's `python -m piezoctl.firmware_defaults` designs the observer with it).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

FW_DIR = Path(__file__).resolve().parents[1]
REPO = FW_DIR.parents[1]
PREFIX = os.environ.get("PREFIX", "arm-none-eabi-")
QEMU = os.environ.get("QEMU", "qemu-system-arm")
QEMU_TIMEOUT_S = 60

# The synthetic sequence of selftest.c (keep in step with the comment there).
_P = (200, 150, 250, 130)
_M = (1000, 1333, 1100, 1500)
_E = ((34, 32, 40, 37), (30, 28, 36, 33), (30, 28, 27, 33))
R_STEP = math.ldexp(10737.0, -30)


def synthetic_inputs(n: int):
    """Yield (x[4], r) exactly as gen_input() in selftest.c (all values exact in float32)."""
    lcg = 12345
    for k in range(n):
        phase = 0 if k < n // 3 else (1 if k < 2 * (n // 3) else 2)
        x = []
        for i in range(4):
            lcg = (lcg * 1664525 + 1013904223) & 0xFFFFFFFF
            noise = (lcg >> 24) - 128
            ph = k % _P[i]
            v = (2 * min(ph, _P[i] - ph) - _P[i] // 2) * _M[i] + 16 * noise
            x.append(math.ldexp(float(v), -_E[phase][i]))
        if k % 397 == 396:
            x[1] = math.nan
        yield x, (R_STEP if k >= 50 else 0.0)


def tools_missing() -> list[str]:
    return [t for t in (PREFIX + "gcc", QEMU, "make") if shutil.which(t) is None]


def make(build_dir: Path, *args: str) -> str:
    """Build both images into build_dir; returns make's stdout (with the size report)."""
    cmd = ["make", "-C", str(FW_DIR), f"BUILD={build_dir}", f"PREFIX={PREFIX}",
           f"PYTHON={sys.executable}", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stdout}\n{res.stderr}")
    return res.stdout


def elf_size(elf: Path) -> dict[str, int]:
    out = subprocess.run([PREFIX + "size", str(elf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()[1].split()
    text, data, bss = (int(v) for v in out[:3])
    return {"text": text, "data": data, "bss": bss, "flash": text + data, "ram": data + bss}


_PR_SET_PDEATHSIG = 1
_prctl = None


def die_with_parent(parent: int | None = None) -> None:
    """Ask the kernel to send this process SIGTERM when its parent ends (Linux
    ``PR_SET_PDEATHSIG``), for whatever reason, SIGKILL included; end at once if the parent
    is already gone. As a ``preexec_fn`` (see :func:`popen_kwargs`) it makes a QEMU's
    ``timeout`` wrapper or a bridge die with the Python process that started it:
    ``timeout`` passes the SIGTERM on to QEMU (no orphan QEMU waiting on its port after
    ``make hil-servo`` is killed). A no-op where prctl is not available.

    Parameters
    ----------
    parent : int, optional
        The pid the caller expects as its parent (default: the current parent).
    """
    if _prctl is None:
        return
    _prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if parent is not None and os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)


def _load_prctl() -> None:
    global _prctl
    if _prctl is None and sys.platform.startswith("linux"):
        import ctypes

        try:
            _prctl = ctypes.CDLL(None, use_errno=True).prctl
        except (OSError, AttributeError):
            _prctl = None


def popen_kwargs() -> dict:
    """``subprocess`` keyword arguments for a child that must not outlive this process
    (prctl is resolved here, in the parent: the forked child only calls it)."""
    _load_prctl()
    me = os.getpid()
    return {"preexec_fn": lambda: die_with_parent(me)}


def qemu_cmd(elf: Path, *extra: str) -> list[str]:
    return ["timeout", str(QEMU_TIMEOUT_S), QEMU, "-M", "mps2-an386", "-nographic",
            "-monitor", "none", "-icount", "shift=0", *extra, "-kernel", str(elf)]


@dataclass
class SelfTest:
    returncode: int
    banner: str = ""
    steps: list[tuple[int, ...]] = field(default_factory=list)  # (u, u_unsat, s, z, fhat, status) bits
    checksum: int | None = None
    cal: tuple[int, int, int] | None = None                      # instructions, ticks, counter_hz
    bench: dict[str, tuple[int, ...]] = field(default_factory=dict)
    end: bool = False
    raw: str = ""

    def instr_per_tick(self) -> float:
        assert self.cal is not None
        return self.cal[0] / self.cal[1]


def run_selftest(elf: Path) -> SelfTest:
    res = subprocess.run(
        qemu_cmd(elf, "-semihosting-config", "enable=on,target=native", "-serial", "stdio"),
        capture_output=True, text=True, timeout=QEMU_TIMEOUT_S + 30, **popen_kwargs())
    st = SelfTest(res.returncode, raw=res.stdout + res.stderr)
    for line in res.stdout.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "PZFW":
            st.banner = line
        elif f[0] == "S" and len(f) == 8:
            assert int(f[1]) == len(st.steps), f"step index out of order: {line}"
            st.steps.append(tuple(int(v, 16) for v in f[2:]))
        elif f[0] == "CHK":
            st.checksum = int(f[1], 16)
        elif f[0] == "CAL":
            st.cal = tuple(int(v) for v in f[1:4])
        elif f[0] == "BENCH":
            st.bench[f[1]] = tuple(int(v) for v in f[2:])
        elif f[0] == "END":
            st.end = True
    return st


def fnv1a(words) -> int:
    h = 2166136261
    for w in words:
        for i in range(4):
            h ^= (w >> (8 * i)) & 0xFF
            h = (h * 16777619) & 0xFFFFFFFF
    return h


def f32(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits))[0]


# ---- the control image with its UART on a loopback TCP socket --------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_process(proc: subprocess.Popen) -> None:
    """End a QEMU process if it still runs: SIGTERM, then SIGKILL after 5 s.

    Parameters
    ----------
    proc : subprocess.Popen
        The process (this module started it).
    """
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class QemuFirmware:
    """QEMU running piezoctl_fw.elf (under `timeout`) with UART0 on tcp 127.0.0.1:port.

    QEMU waits (wait=on) for the first connection before it starts the guest; connect with
    ``piezoctl.engines.remote.FirmwareStepper(self.url, connect_timeout=10)`` (it retries while QEMU
    is still starting). The protocol itself lives in piezoctl.engines.remote, not here.
    """

    def __init__(self, elf: Path, timeout_s: float = QEMU_TIMEOUT_S) -> None:
        self.port = free_port()
        self.url = f"socket://127.0.0.1:{self.port}"
        cmd = qemu_cmd(elf, "-serial",
                       f"tcp:127.0.0.1:{self.port},server=on,wait=on,nodelay=on")
        cmd[1] = str(int(timeout_s))  # timeout's duration
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     **popen_kwargs())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> str:
        """Stop QEMU (SIGTERM, then SIGKILL); returns its stderr for diagnostics."""
        stop_process(self.proc)
        err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()
        return err

    def __enter__(self) -> QemuFirmware:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---- the servo image: host link on UART0, the emulated front end on UART1 --------------
class QemuServo:
    """QEMU running piezoctl_fw.elf with UART0 (host link) and UART1 (front end) on two
    loopback TCP ports (both ``server=on,wait=on``: QEMU starts the guest once both are
    connected, in order UART0 then UART1 -- connect both, each retrying).

    The front end is ``python -m piezoctl_emulator.frontend_bridge`` started by
    :meth:`start_bridge` as its own process (its own interpreter: no GIL shared with the
    host's recorder). Determinism does not depend on any of these timings: the bridge's
    sample frames are the target's sample clock.
    """

    def __init__(self, elf: Path, timeout_s: float = 600.0, icount: bool = False,
                 host_link: str = "pty", host_port: int | None = None,
                 fe_port: int | None = None, host_wait: bool = True) -> None:
        # host_port / fe_port: fixed TCP ports (default: free ones); host_wait False: QEMU
        # starts the guest once the bridge is connected, the host may connect any time
        # later (make qemu-servo); timeout_s 0: no time limit
        self.host_port, self.fe_port = host_port or free_port(), fe_port or free_port()
        self.url = f"socket://127.0.0.1:{self.host_port}"
        wait = "on" if host_wait else "off"
        host = (f"tcp:127.0.0.1:{self.host_port},server=on,wait={wait},nodelay=on"
                if host_link == "tcp" else "pty")
        cmd = qemu_cmd(elf, "-serial", host,
                       "-serial", f"tcp:127.0.0.1:{self.fe_port},server=on,wait=on,nodelay=on")
        cmd[1] = str(int(timeout_s))
        if not icount:  # the bridge is the clock: virtual time plays no part in the result
            i = cmd.index("-icount")
            del cmd[i:i + 2]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     **popen_kwargs())
        self.bridge: subprocess.Popen | None = None
        self._err = b""
        self._pty = threading.Event()
        if host_link != "tcp":
            # QEMU names the pty on stderr (after the front-end UART's connection, as it
            # creates the chardevs in order): collect stderr in the background
            self.url = ""
            threading.Thread(target=self._read_out, args=(self.proc.stdout,), daemon=True).start()
        threading.Thread(target=self._read_out, args=(self.proc.stderr,), daemon=True).start()

    def _read_out(self, stream) -> None:
        for line in iter(stream.readline, b""):
            self._err += line
            m = re.search(rb"(/dev/pts/\d+)", line)
            if m and not self._pty.is_set():
                self.url = m.group(1).decode()
                self._pty.set()

    def host_url(self, timeout: float = 30.0) -> str:
        """The host link's URL (the pty QEMU opened, or the TCP socket URL)."""
        if self.url:
            return self.url
        if not self._pty.wait(timeout):
            raise RuntimeError(f"QEMU did not open a pty: {self._err.decode(errors='replace')}")
        return self.url

    def start_bridge(self, experiment: str, *, bench: str | None = None,
                     inject: str | None = None, trace: Path | None = None,
                     max_samples: int | None = None, timeout: float = 120.0,
                     serve: bool = False, capture: bool = True) -> None:
        cmd = [sys.executable, "-m", "piezoctl_emulator.frontend_bridge", experiment,
               "--connect", f"127.0.0.1:{self.fe_port}", "--timeout", str(timeout)]
        if serve:
            cmd += ["--serve"]
        if bench:
            cmd += ["--bench", bench]
        if inject:
            cmd += ["--inject", inject]
        if trace:
            cmd += ["--trace", str(trace)]
        if max_samples is not None:
            cmd += ["--max-samples", str(max_samples)]
        pipe = subprocess.PIPE if capture else None
        self.bridge = subprocess.Popen(cmd, stdout=pipe, stderr=pipe, text=True,
                                       **popen_kwargs())

    def bridge_result(self, timeout: float = 60.0) -> tuple[int, str, str]:
        """Wait for the bridge to end: (exit code, stdout, stderr)."""
        assert self.bridge is not None
        try:
            out, err = self.bridge.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.bridge.kill()
            out, err = self.bridge.communicate()
            return -9, out, err
        return self.bridge.returncode, out, err

    def close(self) -> str:
        if self.bridge is not None and self.bridge.poll() is None:
            self.bridge.kill()
            self.bridge.communicate()
        stop_process(self.proc)
        return self._err.decode(errors="replace")

    def __enter__(self) -> QemuServo:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_servobench(elf: Path) -> dict[str, tuple[int, int]]:
    """Boot piezoctl_servobench.elf; ``{part: (n, ticks)}`` plus ``"_cal": (instr, ticks)``."""
    res = subprocess.run(
        qemu_cmd(elf, "-semihosting-config", "enable=on,target=native", "-serial", "stdio"),
        capture_output=True, text=True, timeout=QEMU_TIMEOUT_S + 30, **popen_kwargs())
    out: dict[str, tuple[int, int]] = {}
    for line in res.stdout.splitlines():
        f = line.split()
        if f[:1] == ["CAL"]:
            out["_cal"] = (int(f[1]), int(f[2]))
        elif f[:1] == ["PART"]:
            out[f[1]] = (int(f[2]), int(f[3]))
    if res.returncode != 0 or "isr" not in out:
        raise RuntimeError(f"servo bench failed ({res.returncode}): {res.stdout[-1000:]}")
    return out
