"""Shared fixtures: a tmp tracking store, free ports, a real `mlflow server`, a private local
Ray per module, a real `ray start --head` cluster, and the CLI as a subprocess.

Everything runs on 127.0.0.1, under tmp paths, and is stopped by the PID (process group)
we started: other sessions' Ray clusters and servers on this machine are never touched.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest

# The suite's kernels go to a folder of its own under tmp, shared by its subprocesses, Ray
# workers and both xdist workers (set here in the controller before it starts them: they
# inherit the environment); each kernel compiles once, in the first process that needs it,
# while the others wait for it (qlambda/compile.py). Set it to keep kernels between runs:
# QLAMBDA_KERNEL_CACHE=~/.cache/qlambda pytest
os.environ.setdefault("QLAMBDA_KERNEL_CACHE", tempfile.mkdtemp(prefix="qlambda-kernels-"))
# The same for the template of a fresh MLflow store (jobs/run/store_template.py): the suite's
# first new store runs MLflow's migrations, the others copy what they made.
os.environ.setdefault("QLAMBDA_STORE_CACHE", tempfile.mkdtemp(prefix="qlambda-stores-"))

REPO = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
# every subprocess and every Ray worker must import this checkout's jobs/ and qlambda/ (and
# helper modules in tests/), installed or not
PYTHONPATH = os.pathsep.join(p for p in (str(REPO), str(TESTS), os.environ.get("PYTHONPATH"))
                             if p)
SMOKE = ["experiment=smoke", "report=false"]  # the sweep tests' grid: 6 runs of seconds


def pytest_collection_modifyitems(items) -> None:
    """The long end-to-end modules (marked slow) first, each module's tests in their order.

    The suite runs on two xdist workers a module at a time (pyproject's addopts: -n 2
    --dist loadfile --no-loadscope-reorder), and a worker takes the next module in this
    order once it has two tests or fewer left: the long ones first (alphabetically among
    themselves), so the short ones fill in at the end instead of one worker finishing a
    long module alone. The key is the module's mark, so a module stays in one piece."""
    def short(item) -> bool:
        return item.getparent(pytest.Module).get_closest_marker("slow") is None

    items.sort(key=short)  # stable: each module's tests keep their order


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def subprocess_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=PYTHONPATH, PYTHONUNBUFFERED="1")
    env.pop("RAY_ADDRESS", None)  # a sweep under test joins only what the test says
    env.pop("QLAMBDA_DEBUG", None)
    return env | extra


def stop_group(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    """SIGTERM the process group we started (start_new_session=True), then SIGKILL."""
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def wait_for(predicate, timeout: float, what: str, interval: float = 0.25):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


# --- a tmp tracking store -----------------------------------------------------------------
@dataclass
class Store:
    dir: Path

    @property
    def uri(self) -> str:
        return f"sqlite:///{self.dir / 'mlflow.db'}"

    @property
    def overrides(self) -> list[str]:
        return [f"tracking.store_dir={self.dir}"]

    def client(self):
        from mlflow.tracking import MlflowClient

        return MlflowClient(tracking_uri=self.uri)


@pytest.fixture
def tmp_store(tmp_path) -> Store:
    """A store dir under tmp (not created: a sweep creates it, a rejected one must not)."""
    return Store(tmp_path / "qlambda-runs")


def runs_in(uri: str, experiment: str = "qlambda", role: str | None = None) -> list:
    """Every live run of an experiment (optionally only sweeps or points), any status."""
    from mlflow.tracking import MlflowClient

    from jobs import vocab

    if uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).exists():
        return []  # not yet: a client would create the store, racing the sweep creating it
    client = MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return []
    flt = f"tags.`{vocab.TAG_ROLE}` = '{role}'" if role else ""
    runs, token = [], None
    while True:
        page = client.search_runs([exp.experiment_id], flt, max_results=1000, page_token=token)
        runs += page
        token = page.token
        if not token:
            return runs


# --- a real MLflow tracking server ---------------------------------------------------------
class MlflowServer:
    """`mlflow server` on 127.0.0.1 over a SQLite store in ``root``; stop() / start() again
    on the same store and port (what an outage test needs)."""

    def __init__(self, root: Path, port: int | None = None):
        self.root, self.port = root, port or free_port()
        self.proc: subprocess.Popen | None = None
        root.mkdir(parents=True, exist_ok=True)

    @property
    def uri(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def backend_uri(self) -> str:
        return f"sqlite:///{self.root / 'server.db'}"

    def start(self, timeout: float = 120.0) -> MlflowServer:
        log = (self.root / "server.log").open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mlflow", "server", "--host", "127.0.0.1", "--port",
             str(self.port), "--workers", "1", "--backend-store-uri", self.backend_uri,
             "--artifacts-destination", str(self.root / "artifacts")],
            env=subprocess_env(MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false"), cwd=self.root,
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        wait_for(self.healthy, timeout, f"mlflow server on port {self.port}", interval=0.5)
        return self

    def healthy(self) -> bool:
        if self.proc is not None and self.proc.poll() is not None:
            raise AssertionError(f"mlflow server exited with {self.proc.returncode}; see "
                                 f"{self.root / 'server.log'}")
        try:
            with urllib.request.urlopen(f"{self.uri}/health", timeout=2) as reply:
                return reply.status == 200
        except OSError:
            return False

    def stop(self) -> None:
        if self.proc is not None:
            stop_group(self.proc)
            self.proc = None


@pytest.fixture(scope="module")
def mlflow_server(tmp_path_factory):
    server = MlflowServer(tmp_path_factory.mktemp("mlflow-server")).start()
    yield server
    server.stop()


# --- Ray -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ray_local(tmp_path_factory, monkeypatch_module):
    """One private local Ray per test module (ray.init costs seconds); sweeps run in-process
    reuse it. Workers get PYTHONPATH so classes in tests/ import there too, and
    QLAMBDA_TEST_FAULTS, where tests/fault_workers.py reads its fault plan."""
    import ray

    faults = tmp_path_factory.mktemp("faults")
    monkeypatch_module.setenv("QLAMBDA_TEST_FAULTS", str(faults))
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING",
             runtime_env={"env_vars": {"PYTHONPATH": PYTHONPATH,
                                       "QLAMBDA_TEST_FAULTS": str(faults)}})
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


class RayHead:
    """`ray start --head --block` on 127.0.0.1 with a free port and a short --temp-dir of
    its own under /tmp, auth off (RAY_AUTH_MODE=disabled, also in ``env`` for the clients);
    stop() kills exactly it and removes the temp dir (so does a start that fails)."""

    def __init__(self, root: Path, num_cpus: int = 2):
        self.root, self.port, self.num_cpus = root, free_port(), num_cpus
        self.proc: subprocess.Popen | None = None
        self.env = subprocess_env(RAY_AUTH_MODE="disabled")

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def start(self, timeout: float = 120.0) -> RayHead:
        # Ray's socket paths must stay under 108 bytes: not under an xdist worker's tmp dir
        # (nor a long $TMPDIR)
        temp = self.temp = Path(tempfile.mkdtemp(prefix="qlr-", dir="/tmp"))
        log = (self.root / "head.log").open("ab")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--block",
             f"--port={self.port}", "--node-ip-address=127.0.0.1", f"--temp-dir={temp}",
             f"--num-cpus={self.num_cpus}", "--include-dashboard=false",
             "--disable-usage-stats"],
            env=self.env, cwd=self.root, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
        try:
            wait_for(self._answers, timeout, f"ray head on port {self.port}", interval=0.5)
        except BaseException:
            self.stop()
            raise
        return self

    def _answers(self) -> bool:
        if self.proc is not None and self.proc.poll() is not None:
            raise AssertionError(f"ray start exited with {self.proc.returncode}; see "
                                 f"{self.root / 'head.log'}")
        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
            return True
        except OSError:
            return False

    def stop(self) -> None:
        if self.proc is not None:
            stop_group(self.proc, timeout=5.0)  # it drains for 30 s: no need, it is ours
            self.proc = None
            shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    head = RayHead(tmp_path_factory.mktemp("ray-head")).start()
    yield head
    head.stop()


# --- the command line ------------------------------------------------------------------------
def run_cli(args: list[str], cwd: Path, env: dict[str, str] | None = None,
            timeout: float = 600.0) -> subprocess.CompletedProcess:
    """`python -m jobs.sweep ARGS` in ``cwd``, as a user would run it."""
    return subprocess.run([sys.executable, "-m", "jobs.sweep", *args], cwd=cwd,
                          env=env or subprocess_env(), capture_output=True, text=True,
                          timeout=timeout)


def start_cli(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
    """The same, in the background (to interrupt or kill it)."""
    return subprocess.Popen([sys.executable, "-m", "jobs.sweep", *args], cwd=cwd,
                            env=env or subprocess_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def assert_one_line_error(stderr: str, *needles: str) -> None:
    """The contract for bad input: one line, naming the problem, no traceback."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected a one-line error, got {len(lines)} lines:\n{stderr}"
    assert "Traceback" not in stderr, f"a traceback leaked:\n{stderr}"
    for needle in needles:
        assert needle in lines[0], f"the error does not name {needle!r}: {lines[0]}"


# --- what every fault test asserts on the store ----------------------------------------------
COMPARED = ("final_performance", "total_performance", "goals", "updates_per_step",
            "optimum_final")  # every recorded number except CPU time, which no rerun repeats


def undisturbed(specs) -> dict[str, dict[str, float]]:
    """The metrics each point gets when nothing goes wrong: run here, in this process (the
    core gives the same bits in any process)."""
    from jobs.run.worker import WorkerCore

    core, out = WorkerCore(), {}
    for spec in specs:
        payload = core.run(spec.to_dict())
        result = payload["result"]
        out[spec.key] = {"final_performance": result["final_performance"],
                         "total_performance": result["total_performance"],
                         "goals": float(result["goals"]),
                         "updates_per_step": result["updates_per_step"],
                         "optimum_final": payload["optimum"]}
    return out


def assert_store_holds_grid(uri: str, specs, experiment: str = "qlambda",
                            reference: dict | None = None) -> list:
    """The store holds the grid, whatever happened: one FINISHED child run per grid point,
    no point twice, nothing outside the grid, no child run left RUNNING, and every run's
    metrics equal to an undisturbed run of its point. Returns the FINISHED runs."""
    from jobs import vocab

    points = runs_in(uri, experiment, role=vocab.ROLE_POINT)
    running = [r.data.tags.get(vocab.TAG_RUN_KEY) for r in points if r.info.status == "RUNNING"]
    assert not running, f"child runs left RUNNING for points {running}"
    finished = [r for r in points if r.info.status == "FINISHED"]
    keys = [r.data.tags[vocab.TAG_RUN_KEY] for r in finished]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    assert not twice, f"points with more than one FINISHED run: {twice}"
    grid = {s.key for s in specs}
    assert set(keys) == grid, (f"FINISHED keys differ from the grid: missing "
                               f"{sorted(grid - set(keys))}, extra {sorted(set(keys) - grid)}")
    reference = reference if reference is not None else undisturbed(specs)
    for run in finished:
        key = run.data.tags[vocab.TAG_RUN_KEY]
        got = {m: run.data.metrics.get(m) for m in COMPARED}
        assert got == reference[key], (f"point {key}: recorded metrics {got} differ from an "
                                       f"undisturbed run {reference[key]}")
    return finished
