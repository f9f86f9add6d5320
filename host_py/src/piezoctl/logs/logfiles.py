"""The run log as a lab opens it: column units, the ``log.meta.json`` sidecar, other file
formats (Parquet, HDF5, MATLAB), channel selection and decimation, and the CAN bus traffic
in a python-can log format.

``sim`` and ``run`` open their recorder with :func:`open_recorder`; with the default
:class:`LogOptions` (CSV, every column, every sample) that is exactly the plain
:class:`~piezoctl.logs.recorder.Recorder` on ``log.csv``. Otherwise a :class:`LabRecorder`
keeps every sample in memory (the metrics use all of them) and writes the selected
columns of every ``decimate``-th sample:

* ``csv`` is written incrementally (a crash loses at most 0.1 s);
* ``parquet`` / ``hdf5`` / ``mat`` are written when the run ends, from the same rows; while
  it runs they go to ``log.partial.csv`` (so a killed run still leaves a readable log),
  which is removed once the requested files are written (unless ``csv`` was requested).

Every column and its unit is documented once, in :data:`COLUMN_DOCS`; ``docs/log-format.md``
is the same table (a test keeps the two equal).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.logs.recorder import COLUMNS, Recorder

log = logging.getLogger("piezoctl.logfiles")

#: column -> (unit, description). The order is that of :data:`piezoctl.logs.recorder.COLUMNS`.
COLUMN_DOCS: dict[str, tuple[str, str]] = {
    "t": ("s", "sample time k·Ts from the start of the experiment"),
    "r": ("m", "tip reference r_d(t)"),
    "y": ("m", "tip displacement: measured on a bench, φ(l)·q of the plant in sim"),
    "u": ("V", "command sent to the amplifier (after the ±u_limit clip)"),
    "u_unsat": ("V", "command before the clip"),
    "q": ("m", "modal displacement the controller used (true in sim without an observer, "
                "else the observer's estimate; NaN when the controller runs on a target)"),
    "qdot": ("m/s", "modal velocity the controller used (as q)"),
    "Q": ("C", "patch charge the controller used (as q)"),
    "Qdot": ("A", "patch current dQ/dt the controller used (as q)"),
    "s": ("1", "sliding variable of the SMC laws (0 for LQR)"),
    "z": ("m·s", "integral of the tracking error (integral laws)"),
    "fhat": ("V", "MRC hysteresis estimate f̂(Q)"),
    "F_m": ("N", "generalized disturbance force (known in sim; NaN on a bench)"),
    "status": ("1", "controller status word (bits: docs/protocol.md)"),
    "t_wall": ("s", "wall-clock time of the sample from the start of the loop (in run: when "
                    "the measurement arrived)"),
    "latency": ("s", "wall-clock time from the measurement to the command"),
}

FORMATS = ("csv", "parquet", "hdf5", "mat")
SUFFIX = {"csv": ".csv", "parquet": ".parquet", "hdf5": ".h5", "mat": ".mat"}
META_NAME = "log.meta.json"


@dataclass(frozen=True)
class LogOptions:
    """What to record and how (``--format``, ``--channels``, ``--decimate``, ``--live``).

    Attributes
    ----------
    formats : log file formats, any of :data:`FORMATS`
    channels : columns to write (``t`` is always written first); None: all
    decimate : write every ``decimate``-th sample (metrics still use every sample)
    live : called with each flushed block of full rows (the live view); must not block
    info : extra entries for ``log.meta.json`` (bench, transport, clock, overrides...)
    """

    formats: tuple[str, ...] = ("csv",)
    channels: tuple[str, ...] | None = None
    decimate: int = 1
    live: Callable[[np.ndarray], None] | None = None
    info: Mapping[str, Any] = field(default_factory=dict)

    def is_plain(self) -> bool:
        """True for the default output: log.csv only, every channel, every sample, no live view."""
        return (self.formats == ("csv",) and self.channels is None and self.decimate == 1
                and self.live is None)


def parse_formats(text: str) -> tuple[str, ...]:
    """``"parquet,csv"`` -> ("parquet", "csv"); ValueError naming the bad one."""
    out = tuple(dict.fromkeys(x.strip().lower() for x in text.split(",") if x.strip()))
    bad = [f for f in out if f not in FORMATS]
    if bad or not out:
        raise ValueError(f"--format: {', '.join(bad) or repr(text)} is not one of "
                         f"{', '.join(FORMATS)}")
    return out


def parse_channels(text: str) -> tuple[str, ...]:
    """``"r,y,u"`` -> ("t", "r", "y", "u"); ValueError naming an unknown column."""
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in COLUMNS]
    if bad or not names:
        raise ValueError(f"--channels: {', '.join(bad) or repr(text)} is not a log column "
                         f"(columns: {', '.join(COLUMNS)})")
    return ("t", *dict.fromkeys(n for n in names if n != "t"))


class LabRecorder:
    """The :class:`~piezoctl.logs.recorder.Recorder` interface with channel selection,
    decimation, other file formats and a live feed (see the module docstring).

    Parameters
    ----------
    out_dir : Path
        The run's folder.
    opts : LogOptions
        Formats, channels, decimation, live feed.
    flush_interval : float, optional
        Seconds of wall time between flushes of the live feed and the files.
    """

    def __init__(self, out_dir: Path, opts: LogOptions, flush_interval: float = 0.05) -> None:
        self.out_dir = Path(out_dir)
        self.opts = opts
        self.columns = COLUMNS
        chans = opts.channels or COLUMNS
        self._sel = [COLUMNS.index(c) for c in chans]
        self.file_columns = tuple(chans)
        name = "log.csv" if "csv" in opts.formats else "log.partial.csv"
        self._file = Recorder(self.out_dir / name, self.file_columns, flush_interval=0.1)
        self._dec = max(1, int(opts.decimate))
        self._k = 0
        self._rows: list[Sequence[float]] = []
        self._blocks: list[np.ndarray] = []
        self._live_pending: list[Sequence[float]] = []
        self._interval = flush_interval
        self._last = time.monotonic()
        self.paths: list[Path] = []

    def append(self, row: Sequence[float]) -> None:
        """Record one row (all columns, in column order)."""
        self._rows.append(row)
        if self._k % self._dec == 0:
            self._file.append([row[i] for i in self._sel])
        self._k += 1
        if self.opts.live is not None:
            self._live_pending.append(row)
            now = time.monotonic()
            if now - self._last >= self._interval:
                self._feed(now)

    def append_block(self, block: np.ndarray, int_columns: Sequence[str] = ("status",)) -> None:
        """Record many rows at once (the C loop's chunks).

        Parameters
        ----------
        block : ndarray
            Rows x :data:`~piezoctl.logs.recorder.COLUMNS`.
        int_columns : sequence of str, optional
            Columns written as integers.
        """
        block = np.asarray(block, dtype=float)
        self._blocks.append(block)
        first = (-self._k) % self._dec
        self._file.append_block(block[first::self._dec][:, self._sel], int_columns)
        self._k += block.shape[0]
        if self.opts.live is not None:
            self._live(block)

    def _feed(self, now: float) -> None:
        if self._live_pending:
            self._live(np.asarray(self._live_pending, dtype=float))
            self._live_pending = []
        self._last = now

    def _live(self, block: np.ndarray) -> None:
        try:
            self.opts.live(block)  # type: ignore[misc]
        except Exception as exc:  # noqa: BLE001 - the view must never stop the loop
            log.warning("live view feed failed (%s); continuing without it", exc)
            self.opts = LogOptions(self.opts.formats, self.opts.channels, self.opts.decimate,
                                   None, self.opts.info)

    def flush(self, now: float | None = None) -> None:
        """Write what is buffered to the files."""
        self._file.flush()

    def close(self) -> None:
        """Flush, write the other formats and close the files."""
        if self.opts.live is not None:
            self._feed(time.monotonic())
        if self._file._f.closed:
            return
        self._file.close()
        data = self._file.array()
        for fmt in self.opts.formats:
            path = self.out_dir / ("log" + SUFFIX[fmt])
            if fmt != "csv":
                write_log(data, path, fmt)
            self.paths.append(path)
        if "csv" not in self.opts.formats:
            (self.out_dir / "log.partial.csv").unlink(missing_ok=True)

    def __enter__(self) -> LabRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def array(self) -> dict[str, np.ndarray]:
        """Every sample of every column (not decimated), as the metrics need."""
        if self._blocks:
            data = np.vstack(self._blocks)
        else:
            data = np.array(self._rows, dtype=float).reshape(-1, len(COLUMNS))
        return {c: data[:, i] for i, c in enumerate(COLUMNS)}


def open_recorder(out_dir: str | Path, exp: Any = None, opts: LogOptions | None = None
                  ) -> Recorder | LabRecorder:
    """The recorder of a run in ``out_dir``; also writes ``log.meta.json`` (at the start, so
    a crashed run has it too).

    Parameters
    ----------
    out_dir : str or Path
        The run's folder.
    exp : Experiment, optional
        The run's experiment (its name, files and settings are recorded).
    opts : LogOptions, optional
        The log options recorded.
    """
    opts = opts or LogOptions()
    out = Path(out_dir)
    write_meta(out / META_NAME, exp, opts)
    if opts.is_plain():
        return Recorder(out / "log.csv")
    return LabRecorder(out, opts)


# --- writers -------------------------------------------------------------------------

def write_log(data: Mapping[str, np.ndarray], path: str | Path, fmt: str) -> Path:
    """Write a log (by column) as ``fmt`` (``parquet`` | ``hdf5`` | ``mat`` | ``csv``),
    each column with its unit.

    Parameters
    ----------
    data : mapping of str to ndarray
        The log by column (SI units).
    path : str or Path
        The file to write.
    fmt : {"parquet", "hdf5", "mat", "csv"}
        Its format.
    """
    path = Path(path)
    cols = list(data)
    if fmt == "csv":
        with Recorder(path, cols) as rec:
            rec.append_block(np.column_stack([data[c] for c in cols]))
        return path
    if fmt == "parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError as exc:
            raise RuntimeError("--format parquet needs pyarrow (pip install 'piezoctl[lab]')"
                               ) from exc
        fields = [pa.field(c, pa.int64() if c == "status" else pa.float64(),
                           metadata={"unit": COLUMN_DOCS.get(c, ("", ""))[0]}) for c in cols]
        arrays = [pa.array(np.asarray(data[c]).astype(np.int64 if c == "status" else float))
                  for c in cols]
        pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path,
                       compression="zstd")
        return path
    if fmt == "hdf5":
        try:
            import h5py
        except ImportError as exc:
            raise RuntimeError("--format hdf5 needs h5py (pip install 'piezoctl[lab]')") from exc
        with h5py.File(path, "w") as f:
            g = f.create_group("log")
            for c in cols:
                arr = np.asarray(data[c]).astype(np.int64 if c == "status" else float)
                ds = g.create_dataset(c, data=arr, compression="gzip", compression_opts=4,
                                      shuffle=True)
                ds.attrs["unit"] = COLUMN_DOCS.get(c, ("", ""))[0]
                ds.attrs["description"] = COLUMN_DOCS.get(c, ("", ""))[1]
            g.attrs["columns"] = ",".join(cols)
        return path
    if fmt == "mat":
        from scipy.io import savemat

        savemat(path, {"log": {c: np.asarray(data[c], dtype=float) for c in cols},
                       "units": {c: COLUMN_DOCS.get(c, ("", ""))[0] for c in cols},
                       "columns": np.array(cols, dtype=object)},
                do_compression=True, oned_as="column")
        return path
    raise ValueError(f"format: {fmt!r} is not one of {', '.join(FORMATS)}")


# --- the sidecar ---------------------------------------------------------------------

def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def git_revision(start: Path | None = None) -> str | None:
    """``git describe --always --dirty`` of the source tree piezoctl runs from, or None."""
    here = start or Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "describe", "--always", "--dirty",
                              "--abbrev=40"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def column_table() -> list[dict[str, str]]:
    """Name, unit and description of every log column."""
    return [{"name": c, "unit": COLUMN_DOCS[c][0], "description": COLUMN_DOCS[c][1]}
            for c in COLUMNS]


def build_meta(exp: Any = None, opts: LogOptions | None = None) -> dict[str, Any]:
    """The content of ``log.meta.json``.

    Parameters
    ----------
    exp : Experiment, optional
        The run's experiment (its name, files and settings are recorded).
    opts : LogOptions, optional
        The log options recorded.
    """
    opts = opts or LogOptions()
    chans = opts.channels or COLUMNS
    meta: dict[str, Any] = {
        "schema": "piezoctl-log/1",
        "files": ["log" + SUFFIX[f] for f in opts.formats],
        "columns": [c for c in column_table() if c["name"] in chans],
        "decimate": opts.decimate,
        "start_time_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]],
        "versions": {"python": platform.python_version(),
                     **{d: _version(d) for d in ("piezoctl", "piezoctl-emulator", "numpy",
                                                 "scipy", "cffi", "matplotlib")}},
        "git_revision": git_revision(),
    }
    if exp is not None:
        dist = dict(exp.disturbance)
        meta.update({
            "experiment": {"name": exp.name, "source": str(exp.source),
                           "duration_s": exp.duration, "rate_hz": exp.rate_hz,
                           "sample_rate_hz": exp.rate_hz / max(1, opts.decimate),
                           "precision": exp.precision,
                           "reference": {k: getattr(exp.reference, k) for k in
                                         ("kind", "amplitude", "t0", "frequency", "phase",
                                          "offset")},
                           "disturbance": dist, "x0": list(exp.x0),
                           "controller_overrides": dict(exp.controller_overrides)},
            "plant": exp.plant, "controller": exp.controller, "observer": exp.observer,
            "seed": dist.get("seed"),
        })
    meta.update({k: v for k, v in opts.info.items()})
    meta.setdefault("bench", None)
    return meta


def write_meta(path: str | Path, exp: Any = None, opts: LogOptions | None = None) -> Path:
    """Write ``log.meta.json`` (:func:`build_meta`) to ``path``.

    Parameters
    ----------
    path : str or Path
        The ``log.meta.json`` to write.
    exp : Experiment, optional
        The run's experiment (its name, files and settings are recorded).
    opts : LogOptions, optional
        The log options recorded.
    """
    path = Path(path)
    path.write_text(json.dumps(build_meta(exp, opts), indent=2, default=str,
                               ensure_ascii=False) + "\n", encoding="utf-8")
    return path


# --- CAN bus traffic -----------------------------------------------------------------

class _LoggingBus:
    """A python-can bus that also hands every frame sent and received to a writer."""

    def __init__(self, bus: Any, writer: Any) -> None:
        self._bus, self._writer = bus, writer

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout=timeout)
        if msg.timestamp == 0.0:
            msg.timestamp = time.time()
        msg.is_rx = False
        self._writer.on_message_received(msg)

    def recv(self, timeout: float | None = None) -> Any:
        msg = self._bus.recv(timeout=timeout)
        if msg is not None:
            self._writer.on_message_received(msg)
        return msg

    def shutdown(self) -> None:
        try:
            self._bus.shutdown()
        finally:
            self._writer.stop()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)


def attach_can_log(transport: Any, path: str | Path) -> Path:
    """Log every CAN frame of ``transport`` (a :class:`~piezoctl.link.can_transport.CanTransport`)
    to ``path`` in a python-can log format chosen by its suffix (``.asc``, ``.blf``, ...;
    read it back with ``can.LogReader``). ValueError for a transport that is not CAN.

    Parameters
    ----------
    transport : CanTransport
        The CAN transport whose frames are logged.
    path : str or Path
        The log file; its suffix picks the format.
    """
    import can

    bus = getattr(transport, "_bus", None)
    if bus is None:
        raise ValueError(f"--can-log: transport {getattr(transport, 'name', transport)!r} is "
                         "not a CAN bus")
    path = Path(path)
    writer = can.Logger(str(path))
    transport._bus = _LoggingBus(bus, writer)
    return path
