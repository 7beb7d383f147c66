"""jobs.table1 on sweeps recorded in a real SQLite MLflow store.

The store is written here, with MlflowClient and the names of jobs.schema only (not with
jobs.run.tracking), from real qlambda.run_one results on small mazes, so the table is checked
against numbers this file computes from the RunResults themselves. Two sweeps: a complete
one, and a partial one holding a FAILED run, a run of another code version, one of another
results version, a rerun duplicate and a grid point without any run.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mlflow import MlflowClient
from mlflow.entities import Metric, Param

import qlambda
from jobs import vocab
from jobs.report import table1
from jobs.report.figure2 import Counts

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

REPO = Path(__file__).resolve().parent.parent
CODE = "0.1.0+test"
SIZE, STEPS, BLOCK = 10, 6_000, 500
# (algorithm, lambda, beta): the three systems of the smoke preset plus the λ = 0.95 pair
SYSTEMS = (("q", 0.0, 0.0), ("fast", 0.9, 0.2), ("pw", 0.9, 0.2),
           ("fast", 0.95, 0.3), ("pw", 0.95, 0.3))
MAZES, SEEDS = (0, 1), (0, 1)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_counts() -> list[Counts]:
    """Figure 2 data for tests that are not about Figure 2 (tests/test_figure2.py is)."""
    return [Counts(alg, lam, np.full(50, 12 if alg == "fast" else 30))
            for alg in ("pw", "fast") for lam in (0.7, 0.9, 0.99)]


# --- recording a sweep the way the schema says ------------------------------------------


def new_store(root: Path) -> tuple[str, MlflowClient, str]:
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment(vocab.DEFAULT_EXPERIMENT,
                                   artifact_location=(root / "artifacts").as_uri())
    return uri, client, exp


def start_parent(client, exp, preset="smoke", code=CODE, expected=None) -> str:
    """A parent run as jobs.sweep starts one (``expected``: its param ``runs``)."""
    run_params = {"steps": STEPS}
    tags = {vocab.TAG_ROLE: vocab.ROLE_SWEEP, vocab.TAG_PRESET: preset,
            vocab.TAG_SWEEP_ID: f"sweep-{preset}", vocab.TAG_CODE_VERSION: code,
            vocab.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION),
            vocab.TAG_GIT_COMMIT: "0" * 40}
    if expected is not None:
        run_params[vocab.P_RUNS] = expected
    run = client.create_run(exp, tags=tags, run_name=f"{preset}-sweep")
    client.log_batch(run.info.run_id, params=[Param(k, str(v)) for k, v in run_params.items()])
    return run.info.run_id


def record_point(client, exp, parent, algorithm, lam, beta, maze_index, seed, *,
                 status="FINISHED", code=CODE, results_version=None, result=None):
    """One child run with POINT_PARAMS, POINT_METRICS and CURVES; returns (run id, result)."""
    maze = qlambda.generate_maze(maze_index, size=SIZE, blocked=0.2, seed=0)
    system = vocab.system_name(algorithm, lam)
    key = f"{algorithm}-{lam}-{beta}-{maze_index}-{seed}"
    tags = {vocab.TAG_PARENT: parent, vocab.TAG_ROLE: vocab.ROLE_POINT,
            vocab.TAG_RUN_KEY: key, vocab.TAG_PRESET: "smoke", vocab.TAG_SYSTEM: system,
            vocab.TAG_CODE_VERSION: code,
            vocab.TAG_RESULTS_VERSION: str(results_version or qlambda.RESULTS_VERSION)}
    run_id = client.create_run(exp, tags=tags, run_name=f"{system} maze {maze_index}").info.run_id
    params = dict(algorithm=algorithm, lam=lam, beta=beta, gamma=0.99, alpha0=1.0, cutoff=0.01,
                  rescale_threshold=1e-6, trace="accumulating", trace_floor=None,
                  pw_rate="own", maze_index=maze_index,
                  maze_seed=0, maze_size=SIZE, maze_blocked=0.2,
                  shortest_path=maze.shortest_path, steps=STEPS, seed=seed,
                  monitor_every=BLOCK, final_window=BLOCK)
    assert set(params) == set(vocab.POINT_PARAMS), "the fixture must log exactly POINT_PARAMS"
    client.log_batch(run_id, params=[Param(k, str(v)) for k, v in params.items()])
    if status == "FINISHED":
        result = result or qlambda.run_one(maze, algorithm, lam=lam, beta=beta, steps=STEPS,
                                           seed=seed, monitor_every=BLOCK, final_window=BLOCK)
        now = int(time.time() * 1000)
        scalars = {vocab.M_FINAL: result.final_performance,
                   vocab.M_TOTAL: result.total_performance, vocab.M_CPU: result.cpu_time_s,
                   vocab.M_UPDATES_PER_STEP: result.updates / result.steps,
                   vocab.M_GOALS: result.goals, vocab.M_OPTIMUM: maze.optimum(window=BLOCK)}
        metrics = [Metric(k, float(v), now, 0) for k, v in scalars.items()]
        curves = {vocab.C_REWARD: result.curve, vocab.C_CUMULATIVE: np.cumsum(result.curve),
                  vocab.C_CPU: np.cumsum(result.cpu_curve)}
        for name, values in curves.items():
            metrics += [Metric(name, float(v), now, int(s))
                        for s, v in zip(result.block_ends, values, strict=True)]
        client.log_batch(run_id, metrics=metrics)
    else:
        client.set_tag(run_id, "qlambda.error", "worker died")
    client.set_terminated(run_id, status)
    return run_id, result


def listed(algorithm, lam, beta, maze, run_id, skipped=False) -> dict:
    """One entry of the parent's runs.json, as jobs.sweep writes it."""
    entry = {"key": f"{algorithm}-{lam}-{beta}-{maze}-0", "system": vocab.system_name(
        algorithm, lam), "algorithm": algorithm, "lam": lam, "beta": beta, "maze_index": maze,
        "seed": 0}
    if run_id:
        entry |= {"run_id": run_id, "status": "FINISHED"} | ({"skipped": True} if skipped else {})
    return entry


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A store with a complete sweep and a partial one; returns what the tests compare with."""
    root = tmp_path_factory.mktemp("store")
    uri, client, exp = new_store(root)
    complete = start_parent(client, exp, expected=len(SYSTEMS) * len(MAZES) * len(SEEDS))
    results, run_ids = {}, {}
    for algorithm, lam, beta in SYSTEMS:
        for maze in MAZES:
            for seed in SEEDS:
                run_id, result = record_point(client, exp, complete, algorithm, lam, beta,
                                              maze, seed)
                results.setdefault(vocab.system_name(algorithm, lam), []).append(result)
                run_ids[(algorithm, maze, seed)] = run_id
    client.set_terminated(complete, "FINISHED")

    # A later sweep of newer code that reused the Q-learning runs by their keys (as the
    # sweep does), ran Fast Q(0.9) on maze 0 and was interrupted before maze 1.
    resumed = start_parent(client, exp, preset="resumed", code="0.2.0+new")
    fast_id, _ = record_point(client, exp, resumed, "fast", 0.9, 0.2, 0, 0, code="0.2.0+new",
                              result=results["Fast Q(0.9)"][0])
    listing = [listed("q", 0.0, 0.0, 0, run_ids[("q", 0, 0)], skipped=True),
               listed("q", 0.0, 0.0, 1, run_ids[("q", 1, 0)], skipped=True),
               listed("fast", 0.9, 0.2, 0, fast_id), listed("fast", 0.9, 0.2, 1, None)]
    client.log_dict(resumed, {"sweep_id": "sweep-resumed", "runs": listing}, vocab.A_RUNS)
    client.set_terminated(resumed, "KILLED")

    partial = start_parent(client, exp, expected=6)
    reused = results["Q-learning"]
    # Q-learning: maze 0 twice (a rerun: only the newer may count), maze 1 FAILED
    _, first = record_point(client, exp, partial, "q", 0.0, 0.0, 0, 0, result=reused[0])
    time.sleep(0.01)
    _, newer = record_point(client, exp, partial, "q", 0.0, 0.0, 0, 0, result=reused[2])
    record_point(client, exp, partial, "q", 0.0, 0.0, 1, 0, status="FAILED")
    # Fast Q(0.9): maze 0 fine, maze 1 from another code version
    fast = results["Fast Q(0.9)"]
    record_point(client, exp, partial, "fast", 0.9, 0.2, 0, 0, result=fast[0])
    record_point(client, exp, partial, "fast", 0.9, 0.2, 1, 0, code="0.0.9+old", result=fast[2])
    # PW Q(0.9): maze 0 of another results version; maze 1 never ran
    pw = results["PW Q(0.9)"]
    record_point(client, exp, partial, "pw", 0.9, 0.2, 0, 0, results_version=999, result=pw[0])
    client.set_terminated(partial, "FINISHED")
    return dict(root=root, uri=uri, client=client, complete=complete, partial=partial,
                resumed=resumed, results=results, partial_q=newer, partial_fast=fast[0])


@pytest.fixture(scope="module")
def complete_report(store, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return table1.report_for_sweep(store["uri"], vocab.DEFAULT_EXPERIMENT, store["complete"],
                                   out_dir=out, counts=fake_counts())


def read_csv(path: Path) -> dict[str, dict[str, str]]:
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    return {row["system"]: row for row in csv.DictReader(io.StringIO("\n".join(lines)))}


# --- the table ----------------------------------------------------------------------------


def test_table_has_one_row_per_system_in_the_papers_order(complete_report):
    rows = list(read_csv(complete_report.files["table1.csv"]))
    assert rows == ["Q-learning", "Fast Q(0.9)", "Fast Q(0.95)", "PW Q(0.9)", "PW Q(0.95)"], (
        f"rows or their order are wrong: {rows}")


def test_table_statistics_match_the_runs_results(store, complete_report):
    table = read_csv(complete_report.files["table1.csv"])
    for system, results in store["results"].items():
        row = table[system]
        assert int(row["n_runs"]) == len(MAZES) * len(SEEDS), f"{system}: wrong run count"
        assert int(row["n_mazes"]) == len(MAZES) and int(row["n_seeds"]) == len(SEEDS)
        for column, values in (("final", [r.final_performance for r in results]),
                               ("total", [r.total_performance for r in results]),
                               ("cpu", [r.cpu_time_s for r in results])):
            mean, std = statistics.fmean(values), statistics.stdev(values)
            assert math.isclose(float(row[f"{column}_mean"]), mean, rel_tol=1e-9), (
                f"{system} {column} mean: table {row[f'{column}_mean']}, runs {mean}")
            assert math.isclose(float(row[f"{column}_std"]), std, rel_tol=1e-9, abs_tol=1e-9), (
                f"{system} {column} std: table {row[f'{column}_std']}, runs {std}")


def test_table_puts_the_papers_values_beside_ours_with_their_marks(complete_report):
    md = complete_report.files["table1.md"].read_text()
    q_line = next(line for line in md.splitlines() if line.startswith("| Q-learning"))
    assert "41.5K ± 0.5K" in q_line and "4.5M ± 0.3M" in q_line and "≈ 390 ± 20" in q_line, (
        f"the paper's Q-learning row is not beside ours: {q_line}")
    fast = next(line for line in md.splitlines() if line.startswith("| Fast Q(0.9) "))
    assert "~40.9K ± 1.0K" in fast and "| ? |" in fast, (
        f"the paper's uncertain/lost marks are missing: {fast}")
    table = read_csv(complete_report.files["table1.csv"])
    assert table["PW Q(0.95)"]["paper_total_mean"] == "9700000.0"
    assert table["Fast Q(0.95)"]["paper_time_certain"] == "0"
    assert "Complete sweep: all 20 grid points" in md, "a complete sweep must say so"
    assert "PARTIAL" not in md


def test_latex_table_is_a_booktabs_tabular_of_every_row(complete_report):
    tex = complete_report.files["table1.tex"].read_text()
    assert tex.count(r"\\") == 1 + 5, "header + 5 rows expected"
    assert r"\begin{tabular}" in tex and r"\bottomrule" in tex and r"$\pm$" in tex
    assert "±" not in tex and "≈" not in tex, "raw unicode symbols would break pdflatex"


def test_readme_section_shows_table_verdicts_and_commands(store, complete_report):
    text = complete_report.files["readme.md"].read_text()
    assert f"python -m jobs.table1 --parent-run {store['complete']}" in text, text
    assert "python -m jobs.sweep experiment=smoke" in text
    assert "| Q-learning |" in text and "41.5K ± 0.5K" in text, "no table beside the paper's"
    for claim in complete_report.claims:
        assert f"{claim.number}. **{claim.verdict}**" in text, f"claim {claim.number} missing"


# --- the artifacts -----------------------------------------------------------------------


EXPECTED_FILES = ("table1.md", "table1.csv", "table1.tex", "claims.md", "claims.json", "readme.md",
                  "report.html", "fig4a.png", "fig4b.png", "fig2.png", "cpu_by_lambda.png",
                  "perf_by_lambda.png")


def test_every_file_is_written_and_non_empty(complete_report):
    for name in EXPECTED_FILES:
        path = complete_report.out_dir / name
        assert path.is_file() and path.stat().st_size > 0, f"{name} missing or empty"


def test_pngs_decode_to_real_pictures(complete_report):
    from matplotlib import image

    for name in EXPECTED_FILES:
        if name.endswith(".png"):
            data = (complete_report.out_dir / name).read_bytes()
            assert data.startswith(PNG_MAGIC), f"{name} is not a PNG"
            pixels = image.imread(io.BytesIO(data), format="png")
            assert pixels.shape[0] > 200 and pixels.shape[1] > 400, f"{name}: {pixels.shape}"
            assert pixels[..., :3].std() > 0.05, f"{name} is blank"


def test_artifacts_are_logged_to_the_parent_run(store, complete_report):
    client = store["client"]
    logged = {f.path: f.file_size for f in client.list_artifacts(store["complete"],
                                                                 vocab.A_REPORT_DIR)}
    for name in EXPECTED_FILES + ("table1.json",):
        path = f"{vocab.A_REPORT_DIR}/{name}"
        assert logged.get(path, 0) > 0, f"{path} not logged to the parent run: {sorted(logged)}"
    tags = client.get_run(store["complete"]).data.tags
    assert {"path": vocab.A_TABLE, "type": "table"} in json.loads(
        tags["mlflow.loggedArtifacts"]), "log_table did not register the table for the UI"
    assert tags[vocab.TAG_CLAIMS] == json.loads(
        complete_report.files["claims.json"].read_text())["summary"]


def test_rebuilding_a_report_replaces_the_mlflow_table(store, complete_report, tmp_path):
    table1.report_for_sweep(store["uri"], None, store["complete"], out_dir=tmp_path,
                            counts=fake_counts())
    local = store["client"].download_artifacts(store["complete"], vocab.A_TABLE, tmp_path)
    table = json.loads(Path(local).read_text())
    assert len(table["data"]) == 5, f"log_table appended instead of replacing: {table['data']}"
    assert "system" in table["columns"]


def test_default_is_the_latest_sweep_of_the_experiment(store, tmp_path):
    report = table1.report_for_sweep(store["uri"], vocab.DEFAULT_EXPERIMENT, None,
                                     out_dir=tmp_path, log=False, counts=fake_counts(), echo=False)
    assert report.sweep.run_id == store["partial"], "the latest sweep was not picked"
    assert not report.logged and os.fspath(report) == str(tmp_path / "report.html")


# --- a partial sweep ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def partial_report(store, tmp_path_factory):
    return table1.report_for_sweep(store["uri"], None, store["partial"],
                                   out_dir=tmp_path_factory.mktemp("partial"), log=False,
                                   counts=fake_counts())


def test_partial_sweep_averages_only_good_runs(store, partial_report):
    table = read_csv(partial_report.files["table1.csv"])
    assert set(table) == {"Q-learning", "Fast Q(0.9)"}, f"rows: {sorted(table)}"
    assert table["Q-learning"]["n_runs"] == "1", "a FAILED run or an older rerun was counted"
    assert float(table["Q-learning"]["total_mean"]) == store["partial_q"].total_performance, (
        "the newer of two runs with the same key must be the one in the table")
    assert table["Fast Q(0.9)"]["n_runs"] == "1", "a run of another code version was averaged"
    assert float(table["Fast Q(0.9)"]["total_mean"]) == store["partial_fast"].total_performance


def test_partial_sweep_says_so_and_lists_what_it_left_out(partial_report):
    md = partial_report.files["table1.md"].read_text()
    header = md.split("| System")[0]
    assert "PARTIAL SWEEP: 2 of 6 grid points are in the table" in header, header
    for words in ("FAILED", "other code version: 0.0.9+old", "other results version: 999",
                  "duplicate", "PW Q(0.9), maze 1, seed 0: no run recorded"):
        assert words in md, f"the partial table does not report {words!r}"
    html = partial_report.files["report.html"].read_text()
    assert "PARTIAL SWEEP" in html and "other code version" in html and "0.0.9+old" in html
    assert partial_report.partial and json.loads(
        partial_report.files["claims.json"].read_text())["partial"] is True


def test_claims_of_absent_systems_are_not_applicable(partial_report):
    verdicts = {c.number: c.verdict for c in partial_report.claims}
    assert verdicts[3] == "N/A", "claim 3 needs Fast and PW Q(0.95): absent, so N/A"
    assert verdicts[2] == "N/A" and verdicts[6] == "N/A", verdicts


def test_accepting_other_code_versions_is_explicit(store, tmp_path):
    report = table1.report_for_sweep(store["uri"], None, store["partial"], out_dir=tmp_path,
                                     log=False, accept_code_versions=True, counts=fake_counts())
    table = read_csv(report.files["table1.csv"])
    assert table["Fast Q(0.9)"]["n_runs"] == "2", "--accept-code-versions did not include it"
    assert "other results version" in report.files["table1.md"].read_text(), (
        "a run of another results version must stay out even then")


def test_reused_runs_count_and_the_header_names_their_code_version(store, tmp_path):
    report = table1.report_for_sweep(store["uri"], None, store["resumed"], out_dir=tmp_path,
                                     log=False, counts=fake_counts(), echo=False)
    table = read_csv(report.files["table1.csv"])
    assert table["Q-learning"]["n_runs"] == "2", "runs the sweep reused from runs.json are missing"
    q = store["results"]["Q-learning"]
    assert math.isclose(float(table["Q-learning"]["total_mean"]),
                        statistics.fmean([q[0].total_performance, q[2].total_performance]))
    assert table["Fast Q(0.9)"]["n_runs"] == "1"
    md = report.files["table1.md"].read_text()
    header = md.split("| System")[0]
    assert "PARTIAL SWEEP: 3 of 4 grid points are in the table" in header, header
    assert "Fast Q(0.9), maze 1, seed 0: no run recorded" in md, "the unrun point is not named"
    assert "0.1.0+test (2 runs); 2 of them reused" in header, (
        f"the header must name the other code version in the table: {header}")


def test_echo_prints_the_table_and_the_claims(store, tmp_path):
    stream = io.StringIO()
    table1.report_for_sweep(store["uri"], None, store["complete"], out_dir=tmp_path, log=False,
                            counts=fake_counts(), echo=stream)
    text = stream.getvalue()
    assert "Fast Q(0.95)" in text and "claim 3:" in text and "report.html" in text, text


# --- the command line -----------------------------------------------------------------------


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MLFLOW_TRACKING_URI": "", "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "jobs.table1", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_cli_prints_the_table_and_strict_fails_on_a_failed_claim(store, tmp_path):
    done = run_cli("--tracking-uri", store["uri"], "--parent-run", store["complete"],
                   "--out", str(tmp_path / "out"), "--strict", cwd=tmp_path)
    assert "Traceback" not in done.stderr, done.stderr
    assert "Q-learning" in done.stdout and "claim 7:" in done.stdout, done.stdout
    assert (tmp_path / "out" / "report.html").stat().st_size > 0
    claims = json.loads((tmp_path / "out" / "claims.json").read_text())["claims"]
    failed = [c["number"] for c in claims if c["verdict"] == "FAIL"]
    # 6,000-step runs do not reproduce every claim: --strict must say so by its exit code
    expected = 1 if failed else 0
    assert done.returncode == expected, (
        f"--strict exit {done.returncode} with failed claims {failed}: {done.stderr}")
    if failed:
        assert "FAILED" in done.stderr


# --- the HTML report in a real browser ----------------------------------------------------


def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


IN_CI = os.environ.get("CI") == "true"  # CI must render the report: no Chromium, a failure


@pytest.mark.skipif(chromium() is None and not IN_CI, reason="no Chromium installed: apt-get "
                    "install -y chromium (Debian's package) to render the HTML report")
def test_html_report_renders_in_headless_chromium(complete_report, tmp_path):
    from matplotlib import image

    assert chromium() is not None, ("CI=true but no Chromium on PATH: apt-get install -y "
                                    "chromium (.ci/run does) to render the HTML report")
    shot = tmp_path / "shot.png"
    done = subprocess.run(
        [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}",
         "--window-size=1200,2000", complete_report.html.resolve().as_uri()],
        capture_output=True, text=True, timeout=120)
    assert shot.is_file(), f"Chromium took no screenshot: {done.stderr[-2000:]}"
    pixels = image.imread(str(shot))[..., :3]
    assert pixels.shape[:2] == (2000, 1200), pixels.shape
    assert pixels.std() > 0.05, "the screenshot is blank"
    dark = (pixels.mean(axis=2) < 0.5).mean()
    assert dark > 0.005, f"hardly any text or figure drawn ({dark:.4f} dark pixels)"
    html = complete_report.html.read_text()
    assert "<script" not in html and "<link" not in html and not re.search(
        r'(src|href)="(https?:)?//', html), "the report must be self-contained"
    assert html.count("data:image/png;base64,") == 5, "every figure embedded exactly once"
