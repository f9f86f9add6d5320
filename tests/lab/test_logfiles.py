"""Log files a lab opens anywhere: Parquet / HDF5 / MATLAB equal to the CSV, the
log.meta.json sidecar, channel selection and decimation, the column documentation in
docs/, and the CAN bus traffic in a python-can log."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.logs.logfiles import COLUMN_DOCS
from piezoctl.logs.recorder import COLUMNS, read_log

ROOT = Path(__file__).resolve().parents[2]
EXP = "paper_step_disturbance"


@pytest.fixture(scope="module")
def all_formats(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmt")
    assert main(["sim", EXP, "--out", str(out), "--duration", "0.3", "-q",
                 "--format", "csv,parquet,hdf5,mat"]) == 0
    return out


def test_parquet_hdf5_mat_read_back_equal_to_the_csv(all_formats):
    import h5py
    import pandas as pd
    import scipy.io

    csv = read_log(all_formats / "log.csv")
    assert tuple(csv) == COLUMNS and csv["t"].size == 3000
    pq = pd.read_parquet(all_formats / "log.parquet")
    assert tuple(pq.columns) == COLUMNS
    with h5py.File(all_formats / "log.h5") as f:
        h5 = {c: f["log"][c][()] for c in COLUMNS}
        assert f["log"]["u"].attrs["unit"] == "V" and f["log"]["Qdot"].attrs["unit"] == "A"
    mat = scipy.io.loadmat(all_formats / "log.mat", squeeze_me=True, struct_as_record=False)
    assert mat["units"].u == "V"
    for c in COLUMNS:
        np.testing.assert_array_equal(pq[c].to_numpy(dtype=float), csv[c], err_msg=c)
        np.testing.assert_array_equal(h5[c].astype(float), csv[c], err_msg=c)
        np.testing.assert_array_equal(np.asarray(getattr(mat["log"], c), dtype=float), csv[c],
                                      err_msg=c)
    assert pq["status"].dtype.kind == "i"


def test_sidecar_names_units_experiment_versions(all_formats):
    meta = json.loads((all_formats / "log.meta.json").read_text())
    assert [c["name"] for c in meta["columns"]] == list(COLUMNS)
    units = {c["name"]: c["unit"] for c in meta["columns"]}
    assert units["t"] == "s" and units["y"] == "m" and units["u"] == "V" and units["Q"] == "C"
    assert meta["experiment"]["name"] == EXP and meta["experiment"]["duration_s"] == 0.3
    assert meta["plant"] == "paper" and meta["controller"] == "icsmc_paper"
    assert meta["versions"]["piezoctl"] and meta["versions"]["numpy"]
    assert "start_time_utc" in meta and "git_revision" in meta and "seed" in meta
    assert set(meta["files"]) == {"log.csv", "log.parquet", "log.h5", "log.mat"}
    assert meta["overrides"] == {"experiment.duration": 0.3}


def test_channels_and_decimation(tmp_path):
    out = tmp_path / "d"
    assert main(["sim", EXP, "--out", str(out), "--duration", "0.3", "-q",
                 "--channels", "r,y,u", "--decimate", "10", "--format", "parquet"]) == 0
    import pandas as pd

    full = tmp_path / "full"
    assert main(["sim", EXP, "--out", str(full), "--duration", "0.3", "-q"]) == 0
    ref = read_log(full / "log.csv")
    dec = pd.read_parquet(out / "log.parquet")
    assert list(dec.columns) == ["t", "r", "y", "u"]
    assert len(dec) == 300
    for c in ("t", "r", "y", "u"):
        np.testing.assert_array_equal(dec[c].to_numpy(), ref[c][::10])
    assert not (out / "log.csv").exists() and not (out / "log.partial.csv").exists()
    # the metrics still use every sample
    m_dec = json.loads((out / "metrics.json").read_text())
    m_full = json.loads((full / "metrics.json").read_text())
    assert m_dec["peak_abs_u_V"] == m_full["peak_abs_u_V"]
    meta = json.loads((out / "log.meta.json").read_text())
    assert meta["decimate"] == 10 and meta["experiment"]["sample_rate_hz"] == 1000.0


@pytest.mark.parametrize("args,needle", [
    (["--format", "xlsx"], "--format: xlsx is not one of csv, parquet, hdf5, mat"),
    (["--channels", "r,vel"], "--channels: vel is not a log column"),
    (["--decimate", "0"], "--decimate: must be >= 1"),
])
def test_bad_log_options_are_refused(tmp_path, capsys, args, needle):
    assert main(["sim", EXP, "--out", str(tmp_path / "x"), "-q", *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_docs_column_table_is_the_code():
    """docs/log-format.md lists exactly COLUMNS, in order, with COLUMN_DOCS' units."""
    text = (ROOT / "docs" / "log-format.md").read_text(encoding="utf-8")
    text = text.split("## Columns", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `([^`]+)` \| ([^|]+) \|", text, flags=re.M)
    assert [name for name, _ in rows] == list(COLUMNS)
    for name, unit in rows:
        assert unit.strip() == COLUMN_DOCS[name][0], name
    assert list(COLUMN_DOCS) == list(COLUMNS)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert ",".join(COLUMNS) in readme


def test_can_run_writes_the_bus_traffic_python_can_reads_back(tmp_path):
    """`run --can-log bus.asc` over the emulated slcan adapter: python-can reads the file
    back; every VoltageCommand on it decodes (DBC) to the u the log has for that sample."""
    import subprocess
    import sys

    import can
    import cantools

    emu = Path(sys.executable).parent / "piezoctl-emulator"
    proc = subprocess.Popen([str(emu), EXP, "--can", "slcan-pty", "--watchdog-ms", "1000",
                             "--exit-after-idle", "5"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().split()
        assert line[:1] == ["PIEZOCTL-EMULATOR"], line
        out = tmp_path / "can"
        code = main(["run", EXP, "--transport", f"can:slcan:{line[3]}", "--duration", "0.1",
                     "--out", str(out), "-q", "--can-log", "bus.asc", "--bench", "emulator"])
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert code == 0
    db = cantools.database.load_file(str(ROOT / "config" / "can" / "piezoctl.dbc"))
    cmd = db.get_message_by_name("VoltageCommand_HOST")
    frames = list(can.LogReader(str(out / "bus.asc")))
    commands = [cmd.decode(f.data) for f in frames if f.arbitration_id == cmd.frame_id]
    rx = [f for f in frames if f.is_rx]
    log = read_log(out / "log.csv")
    m = json.loads((out / "metrics.json").read_text())
    assert len(commands) == m["commands_sent"] >= log["t"].size == 1000
    assert len(rx) >= 2 * 1000  # two-frame Measurement per sample
    by_seq = {c["seq"]: c["voltage"] for c in commands[:200]}
    for k in range(0, 200, 17):
        assert by_seq[k % 256] == pytest.approx(log["u"][k], abs=1e-3)
    meta = json.loads((out / "log.meta.json").read_text())
    assert meta["bench"] == "emulator" and meta["transport"].startswith("can:slcan:")
