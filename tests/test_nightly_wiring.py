"""The compose deployment's wiring, without Docker: the same programs, flags and environment
as docker-compose.yml, on 127.0.0.1 with free ports, and three nightlies through them.

PostgreSQL (Debian's server, initialised here in a tmp dir), `mlflow server` on it with the
compose service's flags, a Ray head and a worker with the compose commands and token auth,
and nightlies submitted exactly as the compose `nightly` service submits them
(deploy/nightly-job.sh -> deploy/submit.sh -> `ray job submit`). Only what a machine
without Docker forces is changed: addresses, ports, paths, the worker's CPU count, and a
smaller object store. Everything is stopped by PID.
"""

from __future__ import annotations

import glob
import json
import os
import re
import secrets
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from deploy_support import (
    REPO,
    Service,
    compose,
    free_port,
    healthcheck_argv,
    in_repo,
    replace_options,
    service_argv,
    wait_until,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

PG_BIN = next((Path(d) for d in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)
               if Path(d, "initdb").exists() and Path(d, "postgres").exists()), None)
if PG_BIN is None and shutil.which("initdb") and shutil.which("postgres"):
    PG_BIN = Path(shutil.which("postgres")).parent
if PG_BIN is None:
    pytest.skip("PostgreSQL server binaries (initdb, postgres) not found: "
                "apt-get install -y postgresql", allow_module_level=True)

PG_PASSWORD = secrets.token_hex(16)
RAY_TOKEN = secrets.token_hex(32)
OBJECT_STORE = "200000000"  # compose gives each node 1 GB; these nodes share one small machine
NIGHTLY = "qlambda-nightly"


class Stack:
    """Ports, paths and the running services of the deployment on this machine."""

    def __init__(self, root: Path):
        self.root = root
        self.logs = root / "logs"
        self.logs.mkdir()
        self.work = root / "work"  # the Ray jobs' cwd, as /app is in the image
        self.work.mkdir()
        self.bin = root / "bin"  # `python` and `ray` of this interpreter, first on PATH
        self.bin.mkdir()
        # Scripts that exec this interpreter, not links to it: a venv's python started
        # through a link outside the venv finds no pyvenv.cfg and loses the venv's packages.
        # `ray` is this interpreter's ray, whether or not its script is on PATH.
        here = shlex.quote(sys.executable)
        write_script(self.bin / "python", f'exec {here} "$@"')
        write_script(self.bin / "ray", f'exec {here} -m ray.scripts.scripts "$@"')
        self.ports = {name: free_port() for name in (
            "pg", "mlflow", "gcs", "dashboard", "client", "head_agent", "worker_agent")}
        self.services: list[Service] = []
        self.services_by_name: dict[str, Service] = {}

    @property
    def tracking_uri(self) -> str:
        return f"http://127.0.0.1:{self.ports['mlflow']}"

    @property
    def dashboard(self) -> str:
        return f"http://127.0.0.1:{self.ports['dashboard']}"

    def env(self, service_env: dict) -> dict[str, str]:
        """This machine's environment (its OPENBLAS settings, say) under the service's."""
        inherited = {k: v for k, v in os.environ.items()
                     if k not in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "QLAMBDA_DEBUG")}
        env = inherited | {k: str(v) for k, v in service_env.items()}
        env.update({"PATH": f"{self.bin}:{os.environ['PATH']}", "HOME": str(self.root),
                    "RAY_AUTH_TOKEN": RAY_TOKEN, "PYTHONUNBUFFERED": "1",
                    # jobs and actors import this checkout, as the image's are its copy
                    "PYTHONPATH": str(REPO)})
        if "MLFLOW_TRACKING_URI" in env:
            env["MLFLOW_TRACKING_URI"] = self.tracking_uri
        if "RAY_API_SERVER_ADDRESS" in env:
            env["RAY_API_SERVER_ADDRESS"] = self.dashboard
        return env

    def start(self, name: str, args: list[str], env: dict[str, str], **kwargs) -> Service:
        service = Service(name, args, env, self.logs, **kwargs)
        self.services.append(service)
        self.services_by_name[name] = service
        return service

    def stop(self) -> None:
        for service in reversed(self.services):
            service.stop()


def write_script(path: Path, command: str) -> None:
    path.write_text(f"#!/bin/sh\n{command}\n")
    path.chmod(0o755)


def localized_healthcheck(service: dict, url: str) -> list[str]:
    """The compose healthcheck of ``service``, run here: this python, the repo's script."""
    args = healthcheck_argv(service)
    assert args[0] == "python" and args[1].startswith("/app/"), args
    return [sys.executable, str(in_repo(args[1])), url]


def passes(args: list[str]) -> bool:
    return subprocess.run(args, capture_output=True, timeout=30).returncode == 0


# --- the services -------------------------------------------------------------------------


def start_postgres(stack: Stack, services: dict) -> None:
    """Debian's PostgreSQL as the official image would run it: role and database `mlflow`,
    password auth over TCP. initdb refuses root, so as root it runs as `postgres`."""
    user = None
    if os.geteuid() == 0:
        user = "postgres" if _user_exists("postgres") else "nobody"
    home = Path(tempfile.mkdtemp(prefix="qlpg-"))  # pytest's tmp root is private to root
    stack.pg_home = home
    (home / "pw").write_text(PG_PASSWORD + "\n")
    if user:
        shutil.chown(home, user)
        shutil.chown(home / "pw", user)
    data = home / "data"
    init = subprocess.run(
        [str(PG_BIN / "initdb"), "-D", str(data), "--username=mlflow", "--auth=scram-sha-256",
         f"--pwfile={home / 'pw'}", "--encoding=UTF8", "--no-instructions"],
        capture_output=True, text=True, timeout=120, user=user, group=user,
        extra_groups=[] if user else None)
    assert init.returncode == 0, f"initdb failed: {init.stderr}"
    pg = stack.start("postgres", [
        str(PG_BIN / "postgres"), "-D", str(data), "-h", "127.0.0.1",
        "-p", str(stack.ports["pg"]), "-k", str(home), "-c", "fsync=off"],
        {"PATH": os.environ["PATH"]}, user=user, stop_signal=signal.SIGINT)
    ready = healthcheck_argv(services["postgres"])  # pg_isready --username mlflow ...
    assert ready[0] == "pg_isready", ready
    check = [str(PG_BIN / "pg_isready"), *ready[1:], "--host=127.0.0.1",
             f"--port={stack.ports['pg']}"]
    wait_until(lambda: passes(check), "accepting connections (compose healthcheck)", pg, 60)
    import psycopg2

    connection = psycopg2.connect(host="127.0.0.1", port=stack.ports["pg"], user="mlflow",
                                  password=PG_PASSWORD, dbname="postgres")
    connection.autocommit = True
    with connection.cursor() as cursor:
        cursor.execute("CREATE DATABASE mlflow")  # the image does this for POSTGRES_DB
        cursor.execute("SHOW server_version_num")
        stack.pg_major = int(cursor.fetchone()[0]) // 10000
    connection.close()


def _user_exists(name: str) -> bool:
    import pwd

    try:
        pwd.getpwnam(name)
    except KeyError:
        return False
    return True


def start_mlflow(stack: Stack, services: dict) -> None:
    service = services["mlflow"]
    artifacts = stack.root / "mlartifacts"
    args = replace_options(
        service_argv(service), host="127.0.0.1", port=str(stack.ports["mlflow"]),
        backend_store_uri=f"postgresql+psycopg2://mlflow@127.0.0.1:{stack.ports['pg']}/mlflow",
        artifacts_destination=str(artifacts))
    env = stack.env(service["environment"])
    env["PGPASSWORD"] = PG_PASSWORD
    stack.artifacts = artifacts
    stack.start("mlflow", [str(stack.bin / "python"), "-m", "mlflow", *args[1:]], env,
                cwd=stack.work)


def wait_for_mlflow(stack: Stack, services: dict) -> None:
    check = localized_healthcheck(services["mlflow"], f"{stack.tracking_uri}/health")
    wait_until(lambda: passes(check), "answering /health (compose healthcheck)",
               stack.services_by_name["mlflow"], 120)


def start_ray_head(stack: Stack, services: dict) -> None:
    temp = Path(tempfile.mkdtemp(prefix="qlr-"))  # Ray's socket paths must stay short
    stack.ray_temp = temp
    head_service = services["ray-head"]
    head_args = replace_options(
        service_argv(head_service), port=str(stack.ports["gcs"]), dashboard_host="127.0.0.1",
        dashboard_port=str(stack.ports["dashboard"]), object_store_memory=OBJECT_STORE)
    stack.start("ray-head", head_args + [
        "--node-ip-address=127.0.0.1", f"--temp-dir={temp}",
        f"--ray-client-server-port={stack.ports['client']}",
        f"--dashboard-agent-listen-port={stack.ports['head_agent']}"],
        stack.env(head_service["environment"]), cwd=stack.work)


def start_ray_worker(stack: Stack, services: dict) -> None:
    head_service, worker_service = services["ray-head"], services["ray-worker"]
    check = localized_healthcheck(head_service, f"{stack.dashboard}/api/gcs_healthz")
    wait_until(lambda: passes(check), "answering /api/gcs_healthz (compose healthcheck)",
               stack.services_by_name["ray-head"], 120)
    temp = stack.ray_temp
    worker_args = replace_options(service_argv(worker_service),
                                  address=f"127.0.0.1:{stack.ports['gcs']}",
                                  object_store_memory=OBJECT_STORE)
    worker = stack.start("ray-worker", worker_args + [
        "--num-cpus=1", "--node-ip-address=127.0.0.1", f"--temp-dir={temp}",
        f"--dashboard-agent-listen-port={stack.ports['worker_agent']}"],
        stack.env(worker_service["environment"]), cwd=stack.work)
    wait_until(lambda: cluster_cpus(stack) == 1, "joining the head with 1 CPU", worker, 120)


def ray_api(stack: Stack, path: str, token: str | None = RAY_TOKEN):
    request = urllib.request.Request(f"{stack.dashboard}{path}")
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    with urllib.request.urlopen(request, timeout=10) as reply:
        return json.load(reply)


def cluster_cpus(stack: Stack) -> float:
    nodes = ray_api(stack, "/api/v0/nodes")["data"]["result"]["result"]
    return sum(n["resources_total"].get("CPU", 0) for n in nodes if n["state"] == "ALIVE")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    services = compose()["services"]
    stack = Stack(tmp_path_factory.mktemp("deployment"))
    try:
        start_postgres(stack, services)
        start_mlflow(stack, services)  # the server and the cluster start side by side
        start_ray_head(stack, services)
        wait_for_mlflow(stack, services)
        start_ray_worker(stack, services)  # once the head answers, as depends_on says
        yield stack
    finally:
        stack.stop()
        for attribute in ("ray_temp", "pg_home"):
            if hasattr(stack, attribute):
                shutil.rmtree(getattr(stack, attribute), ignore_errors=True)


# --- what the services themselves enforce -------------------------------------------------


def status_of(url: str, host: str | None = None, token: str | None = None) -> int:
    request = urllib.request.Request(url)
    if host:
        request.add_header("Host", host)
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status
    except urllib.error.HTTPError as error:
        return error.code


def test_mlflow_answers_the_compose_host_names_and_refuses_others(stack):
    url = f"{stack.tracking_uri}/api/2.0/mlflow/experiments/search?max_results=1"  # not /health:
    # health checks are exempt from the Host check
    assert status_of(url, host="mlflow:5000") == 200, "compose clients' Host header refused"
    assert status_of(url, host=f"localhost:{stack.ports['mlflow']}") == 200
    assert status_of(url, host="attacker.example") in (400, 403), "--allowed-hosts not in force"


def test_ray_refuses_requests_without_the_token(stack):
    assert status_of(f"{stack.dashboard}/api/jobs/") == 401, "token auth is off"
    assert status_of(f"{stack.dashboard}/api/jobs/", token="0" * 64) == 403
    assert status_of(f"{stack.dashboard}/api/jobs/", token=RAY_TOKEN) == 200


def test_postgres_is_the_major_version_compose_runs(stack):
    image = compose()["services"]["postgres"]["image"]
    assert image.startswith(f"postgres:{stack.pg_major}"), (
        f"compose runs {image}, the tests PostgreSQL {stack.pg_major}")


# --- three nights ---------------------------------------------------------------------------


def submit_nightly(stack: Stack, *overrides: str) -> subprocess.CompletedProcess:
    """What the compose nightly service's cron runs, with .env's NIGHTLY_OVERRIDES set to
    the smoke preset on 5 mazes (the fewest a paired comparison judges) and the claims left
    to the unit tests (the smoke runs are too short to bear them out)."""
    service = compose()["services"]["nightly"]
    env = stack.env(service["environment"])
    env["NIGHTLY_OVERRIDES"] = "experiment=smoke maze.count=5 nightly.claims_must_hold=none"
    env["QLAMBDA_ENV_FILE"] = str(stack.root / "no-saved-env")  # not under cron here
    result = subprocess.run([str(REPO / "deploy" / "nightly-job.sh"), *overrides], env=env,
                            capture_output=True, text=True, timeout=600, cwd=stack.root)
    (stack.logs / f"nightly-{len(list(stack.logs.glob('nightly-*')))}.log").write_text(
        result.stdout + result.stderr)
    return result


def nightly_parents(stack: Stack) -> list:
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=stack.tracking_uri)
    experiment = client.get_experiment_by_name(NIGHTLY)
    assert experiment is not None, f"no experiment {NIGHTLY!r} on the server"
    runs = client.search_runs([experiment.experiment_id], "tags.`qlambda.role` = 'sweep'")
    return sorted(runs, key=lambda r: r.info.start_time)


def summary_of(stack: Stack, run_id: str) -> str:
    from mlflow import MlflowClient

    from jobs.vocab import A_NIGHTLY_SUMMARY

    client = MlflowClient(tracking_uri=stack.tracking_uri)
    return Path(client.download_artifacts(run_id, A_NIGHTLY_SUMMARY,
                                          tempfile.mkdtemp(dir=stack.root))).read_text()


def explain(result: subprocess.CompletedProcess, stack: Stack) -> str:
    head = stack.services_by_name["ray-head"]
    return (f"exit {result.returncode}\n--- stdout\n{result.stdout[-6000:]}\n--- stderr\n"
            f"{result.stderr[-3000:]}\n--- ray-head log\n{head.log_tail(20)}")


def test_three_nightlies_through_the_deployment(stack):
    from jobs import vocab
    from jobs.ops import nightly
    from jobs.run.grid import TrackingOptions
    from jobs.run.tracking import Tracker

    # night 1: nothing to compare with but the paper
    first = submit_nightly(stack, "nightly.date=2026-01-01")
    assert first.returncode == 0, explain(first, stack)
    assert "no previous successful nightly" in first.stdout, explain(first, stack)
    assert "succeeded" in first.stdout + first.stderr, "not run as a Ray job"
    (run1,) = nightly_parents(stack)
    tags = run1.data.tags
    assert tags[vocab.TAG_NIGHTLY] == "2026-01-01"
    assert tags[vocab.TAG_NIGHTLY_STATUS] == "ok"
    assert tags[vocab.TAG_NIGHTLY_BASELINE] == "paper"
    assert summary_of(stack, run1.info.run_id).startswith("# Nightly 2026-01-01: OK")
    assert_stored_in_postgres_and_the_artifact_dir(stack, run1.info.run_id)

    # night 2: compared with night 1, and the same code reproduces it exactly
    second = submit_nightly(stack, "nightly.date=2026-01-02")
    assert second.returncode == 0, explain(second, stack)
    run1, run2 = nightly_parents(stack)
    assert f"will compare with nightly {run1.info.run_id}" in second.stdout, explain(second, stack)
    assert run2.data.tags[vocab.TAG_NIGHTLY_BASELINE] == run1.info.run_id
    assert run2.data.tags[vocab.TAG_NIGHTLY_STATUS] == "ok"
    summary = summary_of(stack, run2.info.run_id)
    assert f"nightly `{run1.info.run_id}`" in summary, summary
    before = nightly.night_from_store(stack.tracking_uri, run1.info.run_id)
    now = nightly.night_from_store(stack.tracking_uri, run2.info.run_id)
    assert {r.system: r.total.mean for r in now.rows} == {
        r.system: r.total.mean for r in before.rows}, "two nightlies of one code differ"
    assert len(now.rows) == 3 and all(r.n_runs == 5 for r in now.rows), now.rows

    # night 3: an injected regression (half the goal reward: every total falls far, on every
    # maze, so the paired change is significant) fails the nightly
    third = submit_nightly(stack, "nightly.date=2026-01-03", "run.goal_reward=500")
    assert third.returncode != 0, explain(third, stack)
    assert "REGRESSION" in third.stdout and re.search(r"total performance of .+ moved",
                                                      third.stdout), explain(third, stack)
    run3 = nightly_parents(stack)[-1]
    assert run3.data.tags[vocab.TAG_NIGHTLY_STATUS] == "regression"
    assert run3.data.tags[vocab.TAG_NIGHTLY_BASELINE] == run2.info.run_id
    assert summary_of(stack, run3.info.run_id).startswith("# Nightly 2026-01-03: REGRESSION")
    # ... and a regressed nightly is nobody's baseline: the next compares with night 2
    tracker = Tracker(TrackingOptions(uri=stack.tracking_uri, store_dir=str(stack.work),
                                      experiment=NIGHTLY, curve_every=None, timeout_s=10,
                                      retry_timeout_s=10))
    assert nightly.previous_nightly(tracker, "smoke", None) == run2.info.run_id


def assert_stored_in_postgres_and_the_artifact_dir(stack: Stack, run_id: str) -> None:
    import psycopg2

    with psycopg2.connect(host="127.0.0.1", port=stack.ports["pg"], user="mlflow",
                          password=PG_PASSWORD, dbname="mlflow") as connection:
        with connection.cursor() as cursor:
            cursor.execute("SELECT count(*) FROM runs")
            (count,) = cursor.fetchone()
    assert count >= 7, f"PostgreSQL holds {count} runs: the parent and 6 children expected"
    stored = [p for p in stack.artifacts.rglob("*") if p.is_file() and run_id in str(p)]
    assert {"summary.md", "table1.md"} <= {p.name for p in stored}, (
        f"the run's artifacts are not in --artifacts-destination: {stored[:20]}")
