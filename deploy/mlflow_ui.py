"""The MLflow UI as a user sees it, in headless Chromium (Selenium with Debian's chromium and
chromium-driver): what tests/test_mlflow_ui.py checks, and the screenshots in docs/img/.

    python deploy/mlflow_ui.py docs/img     # a real smoke sweep, a real `mlflow server`, two PNGs

It starts `mlflow server` on 127.0.0.1 (a free port) over a SQLite store in a temporary
directory (tests/conftest.py's MlflowServer, stopped by the PID it started), runs
`python -m jobs.sweep experiment=smoke` against it, opens the experiment's
runs page and a child run's model metrics page, checks what is drawn there, saves one
screenshot of each, and stops the server.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
# the test suite's own server and helpers (tests/conftest.py; the test extra installs pytest)
from conftest import MlflowServer, subprocess_env, wait_for  # noqa: E402

CURVE = "curve/cumulative_reward"
# The flags a root, offline, headless Chromium needs here (no sandbox as root, no GPU, and no
# background connections to Google, which this machine's closed network refuses).
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                  "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1600,1000")


def chromium_paths() -> tuple[str | None, str | None]:
    """(browser, driver): Debian's chromium and chromium-driver, or None where missing."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    return browser, shutil.which("chromedriver")


@dataclass
class Sweep:
    experiment_id: str
    parent_id: str
    parent_name: str
    children: dict[str, str]  # run id -> run name


def run_smoke_sweep(uri: str, work: Path, env: dict[str, str] | None = None) -> Sweep:
    """`python -m jobs.sweep experiment=smoke` against the server, for real; what it recorded."""
    from mlflow import MlflowClient

    result = subprocess.run(
        [sys.executable, "-m", "jobs.sweep", "experiment=smoke", "report=false",
         f"tracking.uri={uri}", f"tracking.store_dir={work / 'qlambda-runs'}"],
        cwd=work, env=env or dict(os.environ), capture_output=True, text=True, timeout=900)
    if result.returncode != 0:
        raise AssertionError(f"the smoke sweep failed ({result.returncode}):\n"
                             f"{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    client = MlflowClient(tracking_uri=uri)
    experiment = client.get_experiment_by_name("qlambda")
    runs = client.search_runs([experiment.experiment_id], max_results=1000)
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1, f"{len(parents)} parent runs"
    parent = parents[0]
    children = {r.info.run_id: r.info.run_name for r in runs
                if r.data.tags.get("mlflow.parentRunId") == parent.info.run_id}
    return Sweep(experiment.experiment_id, parent.info.run_id, parent.info.run_name, children)


def browser(user_data_dir: Path):
    """Headless Chromium driven by Debian's chromedriver (no Selenium Manager download)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    binary, driver = chromium_paths()
    if not (binary and driver):
        raise RuntimeError("chromium and chromium-driver are needed: "
                           "apt-get install -y chromium chromium-driver")
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={user_data_dir}")
    return webdriver.Chrome(service=Service(executable_path=driver), options=options)


def visible_text(driver) -> str:
    return driver.find_element("tag name", "body").text


# MLflow 3.18's UI picks GenAI or model-training pages from its workflow type, not from the
# experiment's mlflow.experimentKind tag: the URL's workflowType, else the browser's last
# choice (localStorage mlflow.workflowType), else GenAI. A link that opens on the runs says so.
RUNS_QUERY = "workflowType=machine_learning"


def runs_page_url(uri: str, experiment_id: str) -> str:
    """The link the sweep prints: the runs table in the grid's saved view (jobs.vocab)."""
    from jobs import vocab

    return vocab.ui_runs_url(uri, experiment_id)


def metric_page_url(uri: str, experiment_id: str, run_id: str) -> str:
    return f"{uri}/#/experiments/{experiment_id}/runs/{run_id}/model-metrics?{RUNS_QUERY}"


def open_runs_page(driver, uri: str, sweep: Sweep, timeout: float = 60) -> dict[str, bool]:
    """The experiment's runs table, the sweep's children unfolded under their parent as a user
    unfolds them (the +/- button left of the run's name). Returns which runs are drawn."""
    from selenium.webdriver.common.by import By

    driver.get(runs_page_url(uri, sweep.experiment_id))
    wait_for(lambda: sweep.parent_name in visible_text(driver), timeout,
             f"the parent run {sweep.parent_name!r} in the runs table")
    names = list(sweep.children.values())
    if not all(name in visible_text(driver) for name in names):
        row = driver.find_element(By.CSS_SELECTOR, f".ag-row[row-id='{sweep.parent_id}']")
        unfold = "button[data-component-id*='runnamecellrenderer']"
        row.find_element(By.CSS_SELECTOR, unfold).click()
        try:
            wait_for(lambda: all(n in visible_text(driver) for n in names), timeout,
                     "the child runs under the parent", interval=0.5)
        except AssertionError:
            pass  # the caller says which are missing
    text = visible_text(driver)
    shown = {name: name in text for name in [sweep.parent_name, *names]}
    # the saved view's columns (jobs.vocab.RUNS_VIEW_COLUMNS) as headers; ag-grid draws only
    # the columns in sight, so the first few are checked
    headers = " ".join(h.text for h in driver.find_elements(By.CSS_SELECTOR, ".ag-header-cell"))
    return shown | {f"column {c}": c in headers for c in ("total_performance", "beta", "lam")}


def open_metric_page(driver, uri: str, sweep: Sweep, run_id: str,
                     timeout: float = 60) -> int:
    """A child run's model metrics page; returns how many points the drawn
    curve/cumulative_reward line has (the vertices of its SVG path)."""
    driver.get(metric_page_url(uri, sweep.experiment_id, run_id))

    def drawn() -> int:
        # plotly draws a line as an SVG path; the chart is the innermost element holding
        # both its legend "<run name> (curve/cumulative_reward)" and such a path
        return driver.execute_script("""
            const legend = '(' + arguments[0] + ')';
            const plots = [...document.querySelectorAll('div')].filter(d =>
                d.innerText && d.innerText.includes(legend)
                && d.querySelector('svg.main-svg .scatterlayer path.js-line'));
            if (!plots.length) return 0;
            const plot = plots.reduce((a, b) => a.contains(b) ? b : a);
            const d = plot.querySelector('svg.main-svg .scatterlayer path.js-line')
                .getAttribute('d') || '';
            return (d.match(/[ML]/g) || []).length;
        """, CURVE)

    return wait_for(drawn, timeout, f"the {CURVE} chart drawn", interval=0.5)


def main(argv: list[str]) -> int:
    out_dir = Path(argv[0] if argv else REPO / "docs" / "img").resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="qlambda-ui-") as tmp:
        root = Path(tmp)
        server = MlflowServer(root / "server").start()
        try:
            sweep = run_smoke_sweep(server.uri, root, env=subprocess_env())
            driver = browser(root / "chromium")
            try:
                shown = open_runs_page(driver, server.uri, sweep)
                time.sleep(1)  # let the table settle before the picture
                driver.save_screenshot(str(out_dir / "mlflow-runs.png"))  # also to see a miss
                assert all(shown.values()), f"not drawn on the runs page: {shown}"
                child = next(iter(sweep.children))
                points = open_metric_page(driver, server.uri, sweep, child)
                time.sleep(1)
                driver.save_screenshot(str(out_dir / "mlflow-metric.png"))
            finally:
                driver.quit()
        finally:
            server.stop()
    print(f"runs page: {sum(shown.values())}/{len(shown)} runs drawn; {CURVE}: {points} "
          f"points; screenshots in {out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
