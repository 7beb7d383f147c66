"""The vocabulary shared by everything that writes to or reads from the MLflow store, and by
every command line: tags, params, metrics, curves, artifact names, exit codes, store URIs.

The sweep writes runs with these names; the report and the nightly read them back. Change a
name here and both sides follow; change what a number *means* and bump
``qlambda.RESULTS_VERSION`` so old and new runs are never averaged together. Nothing here
imports MLflow, Ray or Hydra: every wing may import this module.
"""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from qlambda.learners import COMMON, REGISTRY

DEFAULT_EXPERIMENT = "qlambda"
DEFAULT_STORE_DIR = "qlambda-runs"  # local default: <dir>/mlflow.db and <dir>/artifacts
STORE_FILE = "mlflow.db"  # the SQLite file of a local store, in its store dir

# --- exit codes of every command (python -m jobs.sweep, table1, nightly) --------------------
EXIT_OK = 0
EXIT_FAILED = 1  # the command ran and what it checked failed:
EXIT_RUNS_FAILED = EXIT_FAILED  # sweep: runs failed after their retries (they are listed)
EXIT_CLAIM_FAILED = EXIT_FAILED  # table1 --strict: a claim FAILs
EXIT_REGRESSION = EXIT_FAILED  # nightly: a regression (the summary says which)
EXIT_USAGE = 2  # bad input, unreachable store or cluster: nothing was started, nothing written
EXIT_INTERNAL = 3  # a bug, or an environment that cannot run the sweep (SetupError)
EXIT_ABORTED = 4  # the sweep started but could not go on (SweepAborted)
EXIT_SIGINT = 130  # interrupted (Ctrl-C); the next invocation resumes
EXIT_SIGTERM = 143

# --- run statuses (MLflow's) -------------------------------------------------------------
FINISHED, FAILED, KILLED, RUNNING = "FINISHED", "FAILED", "KILLED", "RUNNING"

# --- tags --------------------------------------------------------------------------------
TAG_ROLE = "qlambda.role"  # ROLE_SWEEP on parent runs, ROLE_POINT on child runs
ROLE_SWEEP = "sweep"
ROLE_POINT = "point"
TAG_RUN_KEY = "qlambda.run_key"  # stable hash of everything that determines a result
TAG_PRESET = "qlambda.preset"  # the experiment preset (table1, smoke, ...)
TAG_SWEEP_ID = "qlambda.sweep_id"  # hash of the resolved grid: same grid, same id
TAG_CODE_VERSION = "qlambda.code_version"  # package version + git commit
TAG_RESULTS_VERSION = "qlambda.results_version"  # qlambda.RESULTS_VERSION of the result
TAG_SYSTEM = "qlambda.system"  # "Q-learning", "Fast Q(0.95)", "PW Q(0.95)", ...
TAG_HOST = "qlambda.host"  # parent: the host its driver ran on
TAG_DRIVER = "qlambda.driver"  # parent: host:pid of the sweep's driver (finds stale sweeps)
TAG_HEARTBEAT = "qlambda.heartbeat"  # parent: epoch seconds of its driver's last sign of life
TAG_ERROR = "qlambda.error"  # one line: why a run FAILED (child: traceback in A_ERROR)
TAG_ATTEMPTS = "qlambda.attempts"  # child: how many times it was started
TAG_WORKER = "qlambda.worker"  # child: host:pid of the actor that produced the result
TAG_PACKAGES = "qlambda.packages"  # child: "numpy=... numba=... ray=..."
TAG_CLAIMS = "qlambda.claims"  # parent: the report's verdicts, "5 PASS, 1 FAIL, 1 N/A"
TAG_CLAIM = "qlambda.claim."  # parent: + number, "PASS 1.21 [1.15, 1.30]"
TAG_NIGHTLY = "qlambda.nightly"  # parent: ISO date of a nightly reproduction
TAG_NIGHTLY_STATUS = "qlambda.nightly.status"  # parent: NIGHTLY_OK or NIGHTLY_REGRESSION
TAG_NIGHTLY_BASELINE = "qlambda.nightly.baseline"  # parent: the run compared with, or "paper"
NIGHTLY_OK, NIGHTLY_REGRESSION = "ok", "regression"
# the lease of a grid point (jobs.run.tracking.Tracker.holder): a child run RUNNING under a live
# sweep holds its point; a sweep is live while its driver renews TAG_HEARTBEAT
HEARTBEAT_S = 30.0  # how often a driver renews its heartbeat (one tag write)
LEASE_S = 180.0  # a lease whose driver gave no sign of life for this long is abandoned
TAG_GIT_COMMIT = "mlflow.source.git.commit"
TAG_PARENT = "mlflow.parentRunId"
# MLflow 3's UI opens an experiment in its GenAI view ("Send your first trace"), the runs
# behind a toggle. The kind says what the experiment is; MLflow 3.18's UI does not read it
# (it follows the URL's workflowType, else the browser's last choice), so the links the
# commands print carry workflowType=machine_learning (ui_runs_url).
TAG_EXPERIMENT_KIND = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"
# A saved view of the runs table (MLflow 3.18 has no per-experiment default columns; a view
# is an experiment tag, listed under "Views" and opened by the link ui_runs_url prints).
RUNS_VIEW = "qlambda-grid"
TAG_RUNS_VIEW = f"mlflow.sharedViewState.{RUNS_VIEW}"
RUNS_VIEW_COLUMNS = ("tags.`qlambda.system`", "params.`lam`", "params.`beta`",
                     "params.`maze_index`", "params.`seed`", "metrics.`final_performance`",
                     "metrics.`total_performance`", "metrics.`cpu_time_s`")


def runs_view_tag(created_ms: int) -> str:
    """The saved view's tag value: the runs table with the grid's columns."""
    state = json.dumps({"selectedColumns": list(RUNS_VIEW_COLUMNS)})
    return json.dumps({"name": "qlambda grid", "createdAt": created_ms, "state": state})


def ui_runs_url(base: str, experiment_id: str) -> str:
    """The MLflow UI's runs table of an experiment, in the saved view, not the GenAI view."""
    return (f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs"
            f"?workflowType=machine_learning&viewStateShareKey={RUNS_VIEW}")

# --- artifacts -----------------------------------------------------------------------------
A_RUNS = "runs.json"  # parent: every grid point (key, system, maze, seed) and the run holding it
A_CONFIG = "config.yaml"  # parent: the sweep's resolved config
A_PROVENANCE = "provenance.json"  # parent: commit, packages, host, argv
A_ERROR = "error.txt"  # a FAILED child run: the traceback
A_REPORT_DIR = "table1"  # parent: the report's folder
A_TABLE = f"{A_REPORT_DIR}/table1.json"  # the table, logged with log_table
A_RETIMED = "retimed.json"  # under A_REPORT_DIR: CPU times re-measured by rerun_timings
A_NIGHTLY_SUMMARY = "nightly/summary.md"
A_NIGHTLY_COMPARISON = "nightly/comparison.json"

# --- params -------------------------------------------------------------------------------
P_RUNS = "runs"  # parent: how many grid points the sweep has
# A run's record (jobs.run.grid.RunSpec.to_dict: its child run's params, hashed into its run
# key) carries the common learner options (registry.COMMON) and these four, whatever its
# learner: until results version 3 the sweep gave every option to every system, and a learner
# that does not take one records the value it was given then (frozen history, not the
# registry's defaults, so that every recorded run keeps its key). A learner's other options
# are recorded only when they differ from the registry's default (e.g. fast's rescale).
RECORDED_OPTIONS: Mapping[str, Any] = MappingProxyType(
    {"cutoff": 0.01, "pw_rate": "own", "rescale_threshold": 1e-06, "trace_floor": None})
POINT_PARAMS = (  # every child run has these (and the record's other fields)
    "algorithm", *(o.name for o in COMMON), *RECORDED_OPTIONS,
    "maze_index", "maze_seed", "maze_size", "maze_blocked", "shortest_path",
    "steps", "seed", "monitor_every", "final_window",
)

# --- scalar metrics of a child run --------------------------------------------------------
M_FINAL = "final_performance"
M_TOTAL = "total_performance"
M_CPU = "cpu_time_s"
M_UPDATES_PER_STEP = "updates_per_step"
M_GOALS = "goals"
M_OPTIMUM = "optimum_final"  # best possible final_performance on this maze (from shortest_path)
POINT_METRICS = (M_FINAL, M_TOTAL, M_CPU, M_UPDATES_PER_STEP, M_GOALS, M_OPTIMUM)
# each scalar a run measured: its metric and the qlambda.RunResult field it records (M_OPTIMUM
# is the maze's, from the worker)
RESULT_METRICS: Mapping[str, str] = MappingProxyType({
    M_FINAL: "final_performance", M_TOTAL: "total_performance", M_CPU: "cpu_time_s",
    M_UPDATES_PER_STEP: "updates_per_step", M_GOALS: "goals"})

# --- curves of a child run, logged as step metrics (step = environment steps) ---------------
C_REWARD = "curve/reward_per_block"  # reward collected in the block ending at `step`
C_CUMULATIVE = "curve/cumulative_reward"  # reward collected up to `step`
C_CPU = "curve/cpu_seconds"  # cumulative CPU seconds of the learning loop up to `step`
CURVES = (C_REWARD, C_CUMULATIVE, C_CPU)


def system_name(algorithm: str, lam: float) -> str:
    """The paper's name of a system: Q-learning, Fast Q(0.95), PW Q(0.95) (the learner
    registry's display names); an algorithm this code does not know keeps its own name."""
    entry = REGISTRY.get(algorithm)
    return entry.system(lam) if entry else algorithm


# --- store URIs ------------------------------------------------------------------------------
SQLITE_PREFIX = "sqlite:///"


def sqlite_uri(path: str | os.PathLike) -> str:
    """The tracking URI of the SQLite store at ``path`` (made absolute)."""
    return f"{SQLITE_PREFIX}{os.path.abspath(path)}"


def local_store_uri(store_dir: str | os.PathLike) -> str:
    """The tracking URI of the local store in ``store_dir``: <store_dir>/mlflow.db."""
    return sqlite_uri(Path(store_dir) / STORE_FILE)


def sqlite_path(uri: str) -> Path | None:
    """The file of a SQLite tracking URI (None: not one, or in memory)."""
    if not uri.startswith(SQLITE_PREFIX):
        return None
    path = uri[len(SQLITE_PREFIX):]
    return Path(path) if path and path != ":memory:" else None


def default_tracking_uri() -> str:
    """$MLFLOW_TRACKING_URI, else the sweep's local default store (./qlambda-runs)."""
    return os.environ.get("MLFLOW_TRACKING_URI") or local_store_uri(DEFAULT_STORE_DIR)


def is_http(uri: str) -> bool:
    return uri.startswith(("http://", "https://"))


def health_url(uri: str) -> str:
    return uri.rstrip("/") + "/health"


def probe_health(uri: str, timeout_s: float) -> int:
    """GET <uri>/health of a tracking server: its HTTP status (200: OK). Raises OSError
    (urllib's URLError is one) if nothing answers."""
    try:
        with urllib.request.urlopen(health_url(uri), timeout=timeout_s) as reply:
            return reply.status
    except urllib.error.HTTPError as exc:
        return exc.code


def now_ms() -> int:
    """Wall-clock milliseconds, as MLflow stamps runs and metrics."""
    return int(time.time() * 1000)
