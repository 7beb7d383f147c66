"""The MLflow UI as users see it: a real smoke sweep recorded by a real `mlflow server`
(127.0.0.1, a free port, a SQLite store under tmp), opened in headless Chromium through
Selenium and Debian's chromium-driver. Checked on the rendered page, not in the HTML source:

- the experiment's runs page lists the sweep's parent run and, unfolded, its six children;
- a child run's model metrics page draws the curve/cumulative_reward chart (an SVG line).

Under CI=true a missing chromium or chromium-driver fails (.ci/run installs both); elsewhere
these tests skip. deploy/mlflow_ui.py holds the browser steps (and makes docs/img/'s PNGs).
"""

from __future__ import annotations

import os
import sys

import pytest
from conftest import REPO, MlflowServer, subprocess_env

sys.path.insert(0, str(REPO / "deploy"))
import mlflow_ui  # noqa: E402  (deploy/ is not a package)

pytestmark = pytest.mark.slow


def require_chromium() -> None:
    browser, driver = mlflow_ui.chromium_paths()
    missing = [name for name, path in (("chromium", browser), ("chromium-driver", driver))
               if not path]
    if not missing:
        return
    message = f"{', '.join(missing)} not installed (apt-get install -y chromium chromium-driver)"
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true but {message}")
    pytest.skip(message)


@pytest.fixture(scope="module")
def ui(tmp_path_factory):
    """(server, sweep, driver): the server stopped by its PID, the browser quit, at the end."""
    require_chromium()
    root = tmp_path_factory.mktemp("mlflow-ui")
    server = MlflowServer(root / "server").start()
    driver = None
    try:
        sweep = mlflow_ui.run_smoke_sweep(server.uri, root, env=subprocess_env())
        driver = mlflow_ui.browser(root / "chromium-profile")
        yield server, sweep, driver
    finally:
        if driver is not None:
            driver.quit()
        server.stop()


def test_the_runs_page_lists_the_parent_run_and_its_children(ui):
    server, sweep, driver = ui
    assert len(sweep.children) == 6, f"the smoke grid has 6 points: {sweep.children}"
    shown = mlflow_ui.open_runs_page(driver, server.uri, sweep)
    missing = [name for name, drawn in shown.items() if not drawn]
    assert not missing, f"not drawn on the runs page: {missing}"
    # the page a user gets is the runs table, not the GenAI overview
    assert "Send your first trace" not in mlflow_ui.visible_text(driver)


def test_a_child_runs_metric_page_draws_the_cumulative_reward_curve(ui):
    server, sweep, driver = ui
    run_id = next(iter(sweep.children))
    points = mlflow_ui.open_metric_page(driver, server.uri, sweep, run_id)
    # a line, not an empty chart (plotly drops collinear vertices: 20 points draw as ~13)
    assert points >= 2, f"the {mlflow_ui.CURVE} line has {points} vertices"
