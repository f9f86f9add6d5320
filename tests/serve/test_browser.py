"""The page of ``piezoctl serve`` in a real browser: headless Chromium from Debian's
packages (``chromium``, ``chromium-driver``) driven by Selenium. The page loads, the scope
updates, start and stop work, a parameter change reaches the loop and is read back, a
fault shows in words.

Screenshots go to the test's folder, or to ``$PIEZOCTL_SCREENSHOTS`` (docs/img/ holds the
ones docs/serve.md shows: ``PIEZOCTL_SCREENSHOTS=docs/img pytest tests/serve/test_browser.py``).
Without Chromium the tests skip, unless ``PIEZOCTL_REQUIRE_BROWSER=1`` (CI: .ci/run).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from piezoctl.serve import serve_in_thread

ROOT = Path(__file__).resolve().parents[2]
EXP = "sine_icsmc_paper"
CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")

if not (CHROMIUM and DRIVER):
    if os.environ.get("PIEZOCTL_REQUIRE_BROWSER") == "1":
        raise RuntimeError("chromium / chromedriver not installed (apt-get install chromium "
                           "chromium-driver)")
    pytest.skip("chromium / chromedriver not installed", allow_module_level=True)
webdriver = pytest.importorskip("selenium.webdriver")


@pytest.fixture(scope="module")
def browser():
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    o = Options()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,860",
              "--disable-dev-shm-usage"):
        o.add_argument(a)
    o.binary_location = CHROMIUM
    d = webdriver.Chrome(options=o, service=Service(DRIVER))
    yield d
    d.quit()


def _shots(tmp_path: Path) -> Path:
    p = Path(os.environ.get("PIEZOCTL_SCREENSHOTS") or tmp_path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def _until(cond, timeout: float = 30.0, what: str = ""):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _text(d, el_id: str) -> str:
    """The element's text as shown (one script call: the page may rebuild it meanwhile)."""
    return d.execute_script("const e = document.getElementById(arguments[0]);"
                            "return e ? e.innerText.trim() : null", el_id)


def test_page_scope_params_start_stop(browser, tmp_path):
    d = browser
    with serve_in_thread(EXP, tmp_path / "srv", overrides=["experiment.duration=60"]) as srv:
        d.get(srv.url + "#token=" + srv.token)
        _until(lambda: d.execute_script("return window.pz && window.pz.state"), 20, "state")
        assert _text(d, "state-word") == "idle"
        assert d.execute_script("return typeof uPlot") == "function"
        assert len(d.find_elements("css selector", ".uplot")) == 2  # uPlot, no own canvas
        d.find_element("id", "claim").click()
        _until(lambda: "you control" in _text(d, "message"), 10, "the lease")
        # a parameter change: validated, read back, and the loop runs with it
        inp = d.find_element("id", "param-reference.amplitude")
        inp.clear()
        inp.send_keys("3e-6")
        d.find_element("id", "apply").click()
        _until(lambda: _text(d, "readback-reference.amplitude") == "0.000003", 10, "read-back")
        assert "set and read back: reference.amplitude = 0.000003" in _text(d, "message")
        bad = d.find_element("id", "param-experiment.rate_hz")
        bad.clear()
        bad.send_keys("1e9")
        d.find_element("id", "apply").click()
        _until(lambda: "outside 100..100000 Hz" in _text(d, "message"), 10, "the refusal")
        bad.clear()
        bad.send_keys("10000")  # back to the value read back: nothing to send
        d.find_element("id", "start").click()
        _until(lambda: _text(d, "state-word") == "running", 20, "running")
        draws0 = d.execute_script("return pz.draws")
        _until(lambda: d.execute_script("return pz.draws") > draws0 + 10 and
               d.execute_script("return pz.lastT") > 0.5, 30, "the scope to update")
        lat = d.execute_script("return pz.latency.slice(-40)")
        d.save_screenshot(str(_shots(tmp_path) / "serve-running.png"))
        d.find_element("id", "stop").click()
        _until(lambda: _text(d, "state-word").startswith("stopped"), 30, "stopped")
        assert _text(d, "state-word") == ("stopped: stopped by the controlling client, "
                                          "output ramped to 0 V")
        rows = d.execute_script("const o = {}; for (const r of document.querySelectorAll("
                                "'#metric-table tr')) o[r.cells[0].innerText] = "
                                "r.cells[1].innerText; return o")
        assert rows["last command"] == "0 V"
        href = d.find_element("id", "download").get_attribute("href")
        assert href.endswith("/api/runs/1/log.parquet")
        run = tmp_path / "srv" / "run001"
        meta = json.loads((run / "log.meta.json").read_text())
        assert meta["experiment"]["reference"]["amplitude"] == 3e-6
        r = pq.read_table(run / "log.parquet").column("r").to_numpy()
        assert 2.9e-6 < np.max(np.abs(r)) <= 3e-6  # the loop's reference is the one set
        first_state_ms = d.execute_script("return pz.firstStateMs")
        load_ms = d.execute_script("return performance.getEntriesByType('navigation')[0]"
                                   ".loadEventEnd")
    (tmp_path / "browser.json").write_text(json.dumps({"latency_s": lat, "load_ms": load_ms,
                                                       "first_state_ms": first_state_ms}))
    print(f"page: loaded in {load_ms:.0f} ms, first state after {first_state_ms:.0f} ms; "
          f"flush-to-draw latency median "
          f"{1e3 * float(np.median(lat)):.0f} ms, max {1e3 * max(lat):.0f} ms")


def test_a_fault_shows_in_words(browser, tmp_path):
    d = browser
    emu = subprocess.Popen([str(ROOT / ".venv/bin/piezoctl-emulator"), EXP, "--serial", "tcp:0"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        port = int(emu.stdout.readline().split()[4])
        with serve_in_thread(EXP, tmp_path / "srv", transport=f"serial:socket://127.0.0.1:{port}",
                             overrides=["experiment.duration=120"]) as srv:
            d.get(srv.url + "#token=" + srv.token)
            _until(lambda: d.execute_script("return window.pz && window.pz.state"), 20, "state")
            from selenium.webdriver.support.ui import Select

            Select(d.find_element("id", "trig-mode")).select_by_value("fault")
            d.find_element("id", "claim").click()
            _until(lambda: "you control" in _text(d, "message"), 10, "the lease")
            d.find_element("id", "start").click()
            _until(lambda: (d.execute_script("return pz.lastT") or 0) > 0.2, 30, "samples")
            emu.kill()  # the bench goes away mid-run
            _until(lambda: _text(d, "state-word") == "faulted", 30, "faulted")
            fault = _text(d, "fault")
            assert fault.startswith("fault: link error: ") or fault.startswith(
                "fault: link timeout: "), fault
            assert "read failed" in fault or "no measurement for sample" in fault
            assert _text(d, "trig-state").startswith("triggered at t = ")
            d.save_screenshot(str(_shots(tmp_path) / "serve-fault.png"))
            st = srv.session.state()
            assert st["state"] == "faulted" and st["exit_code"] == 3
    finally:
        if emu.poll() is None:
            emu.kill()
        emu.wait(10)
