"""The dashboard in a real browser: headless Chromium (Debian's ``chromium`` and ``chromium-driver``) via Selenium.

(a) a replayed run folder (an in-process run: r3 becomes untrusted at 724.3 s), and (b) a live 8-robot run
over Zenoh, with its own router, the dashboard attached as one more client before the run starts. Checked
from the DOM and the page's state (``window.dashboard``): 8 robot markers whose positions change, node
colours that change, trust chart points for every robot (replay: trust is not on the wire yet), r3's
untrusted event in the log (a click on it jumps the replay there), no console error. The run watched live
must still match the in-process reference (``deploy/crosscheck.py``, the cross-check's tolerances).
Screenshots go to the test's tmp folder. Without a browser (or Selenium) the tests skip, saying so.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import start_router
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.deploy.crosscheck import compare, time_offsets
from trustpatrol.deploy.inprocess import InProcessRun

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[1]
READY_TIMEOUT = 30.0
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--window-size=1600,1000")
LIVE_DURATION_S = 900.0
LIVE_TIME_SCALE = 150.0


def _browser_paths() -> tuple[str, str] | None:
    binary = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
    driver = shutil.which("chromedriver")
    return (binary, driver) if binary and driver else None


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    paths = _browser_paths()
    if paths is None:
        pytest.skip("no headless browser: install Debian's chromium and chromium-driver")
    options = webdriver.ChromeOptions()
    options.binary_location = paths[0]
    profile = tempfile.mkdtemp(prefix="trustpatrol-chromium-")
    for flag in (*FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(paths[1]), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


class Dashboard:
    """A ``python -m trustpatrol.deploy.dashboard`` process and the URL it printed."""

    def __init__(self, *args: str) -> None:
        self.stderr = ""
        self.proc = subprocess.Popen([sys.executable, "-m", "trustpatrol.deploy.dashboard", *args, "--port", "0"],
                                     cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue[str | None] = queue.Queue()

        def pump() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                lines.put(line.strip())
            lines.put(None)

        threading.Thread(target=pump, daemon=True).start()
        try:
            line = lines.get(timeout=READY_TIMEOUT)
        except queue.Empty:
            line = None
        if not line or not line.startswith("ready dashboard "):
            self.stop()
            raise RuntimeError(f"dashboard did not start: {line!r}\n{self.stderr}")
        self.url = line.split()[-1]

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        assert self.proc.stderr is not None
        self.stderr = self.proc.stderr.read()


def wait_for(driver: Any, script: str, timeout: float = 30.0, what: str = "") -> Any:
    """Poll ``script`` (returns a value) until it is truthy; the value."""
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.1).until(lambda d: d.execute_script(script),
                                                                   message=what or script)


def view(driver: Any) -> dict[str, Any]:
    return driver.execute_script("return window.dashboard.view()")


def seek(driver: Any, t: float) -> dict[str, Any]:
    driver.execute_script(f"window.dashboard.pause(); window.dashboard.seek({t})")
    wait_for(driver, f"return window.dashboard.view().time === {t}", 10, f"the page drew t = {t}")
    return view(driver)


def console_errors(driver: Any) -> list[str]:
    errors = [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    return errors + driver.execute_script("return window.dashboard.errors")


def moved(a: dict[str, Any], b: dict[str, Any]) -> set[str]:
    before = {r["id"]: (r["x"], r["y"]) for r in a["robots"]}
    return {r["id"] for r in b["robots"] if before.get(r["id"]) != (r["x"], r["y"])}


# ---------------------------------------------------------------------------------------------- replay
@pytest.fixture(scope="module")
def replay_folder(tmp_path_factory) -> Path:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 900.0})
    folder = tmp_path_factory.mktemp("replay")
    InProcessRun(scenario).run().write(folder)
    return folder


def test_a_replayed_run_folder(browser: Any, replay_folder: Path, tmp_path: Path) -> None:
    dashboard = Dashboard(str(replay_folder))
    try:
        browser.get(dashboard.url)
        wait_for(browser, "return window.dashboard && window.dashboard.ready", what="the replay loaded")
        early, late = seek(browser, 100.0), seek(browser, 400.0)
        assert sorted(r["id"] for r in early["robots"]) == sorted(f"r{i}" for i in range(1, 9))
        assert moved(early, late) == {f"r{i}" for i in range(1, 9)}
        changed = [v for v, fill in late["nodes"].items() if early["nodes"][v] != fill]
        assert len(early["nodes"]) == 32 and changed, "no node changed colour between 100 s and 400 s"
        assert set(late["tauPoints"]) == {f"r{i}" for i in range(1, 9)} and min(late["tauPoints"].values()) > 0
        assert min(late["gammaPoints"].values()) > 0 and late["teamPoints"] > 0
        event = browser.find_element("css selector", 'li.event.untrusted[data-robot="r3"]')
        assert "r3 became untrusted" in event.text
        event.click()
        wait_for(browser, "return Math.abs(window.dashboard.time - 724.264) < 0.01", 10, "the click jumped to 724.3 s")
        assert next(r for r in view(browser)["robots"] if r["id"] == "r3")["untrusted"]
        browser.execute_script("window.dashboard.setSpeed(300); window.dashboard.play()")
        wait_for(browser, "return window.dashboard.time > 760", 20, "the replay plays")
        browser.save_screenshot(str(tmp_path / "dashboard_replay.png"))
        assert console_errors(browser) == []
    finally:
        dashboard.stop()


# ------------------------------------------------------------------------------------------------ live
@pytest.fixture(scope="module")
def live(browser: Any, tmp_path_factory) -> Iterator[dict[str, Any]]:
    """A live run watched by the dashboard: what the page showed along the way, and the run's summary."""
    folder = tmp_path_factory.mktemp("live")
    out = folder / "run"
    router = start_router()
    dashboard = None
    run = None
    try:
        dashboard = Dashboard(str(out), "--router", router.endpoint)
        browser.get(dashboard.url)
        wait_for(browser, "return document.getElementById('overlay-text').textContent.includes('waiting for a run')",
                 what="the page waits for a run")
        run = subprocess.Popen([sys.executable, "-m", "trustpatrol.cli", "run", "--strategy", "central", "--duration",
                                str(LIVE_DURATION_S), "--time-scale", str(LIVE_TIME_SCALE), "--out", str(out), "--quiet",
                                "--router", router.endpoint], cwd=REPO, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        try:
            wait_for(browser, "return window.dashboard.ready && window.dashboard.state === 'live' && "
                              "window.dashboard.view().robots.length === 8", 120, "the run is live")
        except Exception as err:
            run.kill()
            page = browser.execute_script("return [window.dashboard.state, document.getElementById('overlay-text')"
                                          ".textContent, window.dashboard.errors]")
            raise AssertionError(f"the page never showed the run live: {page}\nrun: {run.communicate()[0]}") from err
        first = view(browser)
        wait_for(browser, f"return window.dashboard.view().robots.filter(r => {{ const a = {json.dumps(first['robots'])}"
                          ".find(x => x.id === r.id); return a && (a.x !== r.x || a.y !== r.y); }).length === 8",
                 30, "every robot moved")
        wait_for(browser, f"const before = {json.dumps(first['nodes'])}; const now = window.dashboard.view().nodes; "
                          "return Object.keys(now).some(v => now[v] !== before[v])", 30, "a node changed colour")
        wait_for(browser, "const h = window.dashboard.view().health; return h.rates.visit > 0 && h.rates.pose > 0 "
                          "&& document.getElementById('health').textContent.includes('visit ')", 10,
                 "message rates per channel")
        later = view(browser)
        browser.save_screenshot(str(folder / "dashboard_live.png"))
        output, _ = run.communicate(timeout=LIVE_DURATION_S / LIVE_TIME_SCALE + 120)
        assert run.returncode == 0, output
        wait_for(browser, "return window.dashboard.state === 'ended'", 30, "the page saw the run end")
        yield {"first": first, "later": later, "errors": console_errors(browser), "out": out,
               "summary": json.loads((out / "summary.json").read_text()), "folder": folder}
    finally:
        if run is not None and run.poll() is None:
            run.kill()
            run.wait(10)
        if dashboard is not None:
            dashboard.stop()
        router.stop()


def test_a_live_run_over_zenoh(live: dict[str, Any]) -> None:
    first, later = live["first"], live["later"]
    assert len(first["robots"]) == 8 and first["mode"] == "live"
    assert moved(first, later) == {f"r{i}" for i in range(1, 9)}
    assert any(first["nodes"][v] != fill for v, fill in later["nodes"].items())
    health = later["health"]
    assert health["alive"] == ["authority", *(f"r{i}" for i in range(1, 9))] and health["failed"] == []
    assert health["lag_ms"]["p50"] >= 0 and health["malformed"] == 0 and health["dropped"] == 0
    assert (live["folder"] / "dashboard_live.png").stat().st_size > 10_000
    assert live["errors"] == []


def test_a_run_watched_live_matches_the_in_process_reference(live: dict[str, Any], tmp_path: Path) -> None:
    scenario = load_run_scenario(live["out"] / "scenario.json")
    reference = InProcessRun(scenario).run().write(tmp_path / "reference")
    assert compare(reference, live["summary"]) == [], time_offsets(reference, live["summary"])
    assert live["summary"]["messages"]["malformed"] == 0
    assert os.path.getsize(live["out"] / "visits.csv") > 0
