"""docker-compose.yml and the Dockerfile, checked without a Docker engine.

The file must be valid compose, every command must name modules, configs, scripts and
flags that exist in this checkout and its pinned packages, versions must be pinned and
equal to what the tests run with, and nothing may listen beyond 127.0.0.1.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import urllib.parse
from functools import cache
from importlib import metadata

import pytest
import yaml
from deploy_support import (
    COMPOSE_FILE,
    ENV_EXAMPLE,
    REPO,
    compose,
    example_env,
    healthcheck_argv,
    in_repo,
    job_entrypoint,
    options,
    parse_dotenv,
    published_ports,
    raw_compose,
    referenced_variables,
    run_with_recording_ray,
    service_argv,
    size_bytes,
)

SERVICES = ("postgres", "mlflow", "ray-head", "ray-worker", "sweep", "nightly")
RAY_SERVICES = ("ray-head", "ray-worker", "sweep", "nightly")  # everything that speaks to Ray
SECRETS = ("POSTGRES_PASSWORD", "RAY_AUTH_TOKEN")
LOOPBACK = ("127.0.0.1", "::1")


@pytest.fixture(scope="module")
def services() -> dict:
    return compose()["services"]


def constraints() -> dict[str, str]:
    pins = {}
    for line in (REPO / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name.strip().lower()] = version.strip()
    return pins


def dockerfile() -> str:
    return (REPO / "Dockerfile").read_text()


# --- the compose specification ----------------------------------------------------------


def check_jsonschema(path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec",
         str(path)], capture_output=True, text=True, timeout=120)


def test_compose_file_validates_against_the_compose_spec():
    result = check_jsonschema(COMPOSE_FILE)
    assert result.returncode == 0, f"docker-compose.yml violates the compose spec:\n{result.stdout}"


def test_the_spec_check_catches_a_broken_compose_file(tmp_path):
    broken = raw_compose()
    broken["services"]["mlflow"]["healthcheck"]["retries"] = ["twelve"]  # must be a number
    broken["services"]["ray-head"]["shm_sise"] = "2gb"  # misspelt key
    path = tmp_path / "docker-compose.yml"
    path.write_text(yaml.safe_dump(broken))
    assert check_jsonschema(path).returncode != 0, "check-jsonschema accepted a broken file"


def test_compose_has_every_service_of_the_deployment(services):
    assert set(SERVICES) <= set(services), f"missing services: {set(SERVICES) - set(services)}"


# --- commands name things that exist ----------------------------------------------------


@cache
def click_command(program: str, subcommand: str):
    if program == "ray":
        from ray.scripts.scripts import cli
    else:
        from mlflow.cli import cli
    return cli.commands[subcommand]


def assert_click_accepts(program: str, args: list[str]) -> None:
    """The installed CLI parses these arguments (unknown flags or bad values raise)."""
    command = click_command(program, args[0])
    try:
        command.make_context(f"{program} {args[0]}", list(args[1:]))
    except Exception as error:  # click's UsageError, BadParameter, NoSuchOption
        pytest.fail(f"`{program} {' '.join(args)}` is rejected by the installed {program}: {error}")


def test_mlflow_and_ray_commands_use_flags_the_pinned_versions_have(services):
    for name in ("mlflow", "ray-head", "ray-worker"):
        args = service_argv(services[name])
        assert args[0] in ("mlflow", "ray"), f"{name} runs {args[0]}, not mlflow or ray"
        assert_click_accepts(args[0], args[1:])


def test_scripts_the_services_run_are_in_the_repo_and_executable(services):
    for name, service in services.items():
        for args in (service_argv(service), healthcheck_argv(service)):
            for arg in args:
                if arg.startswith("/app/"):
                    path = in_repo(arg)
                    assert path.is_file(), f"service {name} runs {arg}, but {path} is missing"
                    if path.suffix == ".sh":
                        assert path.stat().st_mode & 0o111, f"{path} is not executable"


def submitted(service: dict, tmp_path, extra_args: tuple[str, ...] = ()) -> list[str]:
    """The command a service's Ray job runs on the head node: the service's entrypoint and
    command run for real, with its environment, a `ray` that records what it is asked."""
    args = service_argv(service) + list(extra_args)
    script = in_repo(args[0])
    env = {k: str(v) for k, v in service.get("environment", {}).items()}
    ray_args, result = run_with_recording_ray(script, args[1:], env, tmp_path)
    assert result.returncode == 0, f"{script.name} failed: {result.stderr}"
    assert ray_args, f"{script.name} did not call ray: {result.stdout}{result.stderr}"
    assert options(ray_args[2:])["address"] == env["RAY_API_SERVER_ADDRESS"]
    return job_entrypoint(ray_args)


def compose_sweep_config(overrides: list[str]):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base=None):
        return hydra_compose(config_name="sweep", overrides=overrides)


def test_the_sweep_service_submits_jobs_sweep_with_a_config_that_composes(services, tmp_path):
    """What `docker compose run --rm sweep [overrides]` starts, composed for real."""
    sweep = services["sweep"]
    for extra, preset in (((), "table1"), (("experiment=smoke",), "smoke")):
        command = submitted(sweep, tmp_path, extra)
        assert command[:3] == ["python", "-m", "jobs.sweep"], command
        assert importlib.util.find_spec("jobs.sweep") is not None, "jobs.sweep does not exist"
        config = compose_sweep_config(command[3:])
        assert config.preset == preset, f"{command} composes preset {config.preset}"
        assert config.tracking.uri == sweep["environment"]["MLFLOW_TRACKING_URI"]
        assert config.cluster.address == "auto", "the job would not join the cluster"


def test_the_nightly_job_submits_jobs_nightly_with_a_config_that_composes(services, tmp_path):
    nightly = services["nightly"]
    assert service_argv(nightly) == ["/app/deploy/nightly-cron.sh"]
    job = {**nightly, "entrypoint": ["/app/deploy/nightly-job.sh"], "command": []}
    command = submitted(job, tmp_path)
    assert command[:3] == ["python", "-m", "jobs.nightly"], command
    assert importlib.util.find_spec("jobs.nightly") is not None, "jobs.nightly does not exist"
    from jobs.ops.nightly import compose_config

    config = compose_config(command[3:])
    assert config.preset == "table1", "the nightly's default preset is not table1"
    assert config.tracking.uri == nightly["environment"]["MLFLOW_TRACKING_URI"]
    assert config.cluster.address == "auto"


# --- pinned versions ------------------------------------------------------------------


def test_constraints_pin_exactly_what_the_tests_run_with():
    """constraints.txt == the installed versions of every declared dependency (transitive)."""
    result = subprocess.run([sys.executable, str(REPO / "deploy" / "freeze_constraints.py"),
                             "--check"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, (
        f"{result.stdout}{result.stderr}: the image would install other versions than the "
        "tests ran with (install with `pip install -c constraints.txt -e '.[test]'`, or "
        "regenerate after an upgrade)")
    for name, version in constraints().items():
        assert metadata.version(name) == version, f"{name}: pinned {version}, installed " \
                                                  f"{metadata.version(name)}"


def test_constraints_leave_out_the_project_itself():
    assert "qlambda" not in constraints(), "constraints.txt pins qlambda itself"


def test_ray_version_is_one_and_the_same_in_compose_dockerfile_constraints_and_here():
    import ray

    compose_ray = {svc["build"]["args"]["RAY_VERSION"]
                   for svc in compose()["services"].values() if "build" in svc}
    match = re.search(r"^ARG RAY_VERSION=(\S+)$", dockerfile(), re.M)
    assert match, "the Dockerfile has no default for ARG RAY_VERSION"
    versions = {"compose build args": compose_ray, "Dockerfile": {match.group(1)},
                "constraints.txt": {constraints()["ray"]}, "installed": {ray.__version__}}
    assert len(set().union(*versions.values())) == 1, f"Ray versions differ: {versions}"


def test_the_image_installs_the_project_under_the_constraints():
    text = dockerfile()
    # the base is a build argument whose default, for users, stays python:3.11-slim
    assert re.search(r"^ARG BASE_IMAGE=python:3\.11-slim$", text, re.M), (
        "the base's default is not python:3.11-slim")
    assert re.search(r"^FROM \$\{BASE_IMAGE\}( AS \w+)?$", text, re.M), (
        "the image is not built FROM ${BASE_IMAGE}")
    base_args = {svc["build"]["args"].get("BASE_IMAGE")
                 for svc in compose()["services"].values() if "build" in svc}
    assert base_args == {"python:3.11-slim"}, f"compose builds from {base_args} by default"
    assert f"{sys.version_info.major}.{sys.version_info.minor}" == "3.11", (
        "the tests run on another Python than the image's 3.11")
    assert re.search(r"pip install -c constraints\.txt \.(\s|$)", text), (
        "the Dockerfile does not install the project with `pip install -c constraints.txt .`")
    for install in re.findall(r"pip install[^\n]*", text):
        assert "-c constraints.txt" in install, f"an unconstrained install: {install}"
    # the mlflow service needs the PostgreSQL driver: it must be pinned too
    assert "psycopg2-binary" in text and "psycopg2-binary" in constraints()


def test_every_service_image_is_pinned(services):
    for name, service in services.items():
        image = service.get("image", "")
        repo, _, tag = image.rpartition(":")
        assert repo and tag and tag != "latest", f"service {name}: image {image!r} is not pinned"
        if "build" not in service:  # pulled, not built: pinned at least to a major version
            assert re.match(r"\d+", tag), f"service {name}: {image!r} has no version tag"
    built = {s["image"] for s in services.values() if "build" in s}
    assert len(built) == 1, f"the project services run different images: {built}"
    assert services["postgres"]["image"].startswith("postgres:15"), (
        "postgres must stay on the major version the wiring test runs (Debian 12's 15)")
    assert raw_compose()["services"]["postgres"]["image"] == (
        "${POSTGRES_IMAGE:-postgres:15-bookworm}"), "the PostgreSQL image is not a setting"


def test_compose_v1_reads_the_file():
    """Debian's docker-compose (1.29, compose v1) rejects a top-level `name:`; the project
    name comes from COMPOSE_PROJECT_NAME in .env instead."""
    assert "name" not in raw_compose(), "docker-compose 1.29 refuses a top-level name:"
    assert parse_dotenv(ENV_EXAMPLE).get("COMPOSE_PROJECT_NAME") == "qlambda"


# --- network exposure and secrets -----------------------------------------------------


def exposed(service: dict) -> list[str]:
    """Published ports reachable from beyond this machine."""
    bad = [f"{host or '*'}:{published}->{target}"
           for host, published, target in published_ports(service) if host not in LOOPBACK]
    if service.get("network_mode") == "host":
        bad.append("network_mode: host")
    return bad


def test_no_port_is_published_beyond_loopback(services):
    for name, service in services.items():
        assert not exposed(service), f"service {name} listens on all interfaces: {exposed(service)}"


def test_the_exposure_check_flags_ports_on_all_interfaces():
    assert exposed({"ports": ["5000:5000"]})
    assert exposed({"ports": ["0.0.0.0:8265:8265"]})
    assert exposed({"ports": [{"target": 5000, "published": 5000}]})
    assert exposed({"network_mode": "host"})
    assert not exposed({"ports": ["127.0.0.1:5000:5000", "[::1]:8265:8265"]})


def test_only_the_mlflow_ui_and_the_ray_dashboard_are_published(services):
    published = {name: [p[2] for p in published_ports(s)] for name, s in services.items()
                 if published_ports(s)}
    assert published == {"mlflow": ["5000"], "ray-head": ["8265"]}, published


def test_secrets_are_required_from_the_environment_and_never_written_down():
    text = COMPOSE_FILE.read_text()
    for secret in SECRETS:
        uses = re.findall(r"\$\{" + secret + r"([^}]*)\}", text)
        assert uses, f"docker-compose.yml does not use {secret}"
        assert all(u.startswith(":?") for u in uses), (
            f"{secret} must be required (${{{secret}:?...}}), not defaulted: {uses}")
        assert parse_dotenv(ENV_EXAMPLE)[secret] == "", f".env.example ships a value for {secret}"
    assert "postgresql+psycopg2://mlflow@" in text, "the backend store URI carries the password"


def test_every_compose_variable_is_documented_in_env_example():
    # COMPOSE_* are compose's own settings (the project name), read from .env, not interpolated
    documented = {name for name in parse_dotenv(ENV_EXAMPLE) if not name.startswith("COMPOSE_")}
    assert referenced_variables() == documented, (
        f"undocumented: {referenced_variables() - documented}; "
        f"documented but unused: {documented - referenced_variables()}")


def test_env_file_is_kept_out_of_git_and_of_the_image():
    for ignore in (".gitignore", ".dockerignore"):
        lines = (REPO / ignore).read_text().splitlines()
        assert ".env" in lines, f"{ignore} does not list .env"


def test_ray_token_auth_is_on_for_every_ray_service(services):
    for name in RAY_SERVICES:
        env = services[name].get("environment", {})
        assert env.get("RAY_AUTH_MODE") == "token", f"{name}: RAY_AUTH_MODE is not token"
        assert env.get("RAY_AUTH_TOKEN") == example_env()["RAY_AUTH_TOKEN"], (
            f"{name}: RAY_AUTH_TOKEN does not come from .env")


# --- the services fit together ------------------------------------------------------


def test_clients_address_the_services_by_their_compose_names_and_ports(services):
    head = options(service_argv(services["ray-head"]))
    mlflow = options(service_argv(services["mlflow"]))
    worker = options(service_argv(services["ray-worker"]))
    assert worker["address"] == f"ray-head:{head['port']}"
    for name in ("sweep", "nightly"):
        env = services[name]["environment"]
        assert env["RAY_API_SERVER_ADDRESS"] == f"http://ray-head:{head['dashboard-port']}"
        assert env["MLFLOW_TRACKING_URI"] == f"http://mlflow:{mlflow['port']}"
    assert services["ray-head"]["environment"]["MLFLOW_TRACKING_URI"] == \
        f"http://mlflow:{mlflow['port']}", "Ray jobs on the head would not find the server"


def test_mlflow_accepts_the_host_names_its_clients_use_and_no_others(services):
    from mlflow.server.security_utils import is_allowed_host_header

    mlflow = options(service_argv(services["mlflow"]))
    allowed = [h.strip() for h in mlflow["allowed-hosts"].split(",")]
    client = urllib.parse.urlparse(services["sweep"]["environment"]["MLFLOW_TRACKING_URI"])
    port = example_env()["MLFLOW_PORT"]
    for host in (client.netloc, f"localhost:{port}", f"127.0.0.1:{port}"):
        assert is_allowed_host_header(allowed, host), f"mlflow would reject Host: {host}"
    assert not is_allowed_host_header(allowed, "attacker.example:5000"), "any host is allowed"


def test_mlflow_is_light_and_stores_on_postgres_and_the_artifact_volume(services):
    service = services["mlflow"]
    flags = options(service_argv(service))
    assert flags["workers"] == "1"
    assert flags["backend-store-uri"].startswith("postgresql+psycopg2://mlflow@postgres:5432/")
    assert "serve-artifacts" in flags
    assert service["environment"]["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] == "false"
    assert service["environment"]["PGPASSWORD"] == example_env()["POSTGRES_PASSWORD"]
    volumes = {v.split(":")[1]: v.split(":")[0] for v in service["volumes"]}
    assert volumes.get(flags["artifacts-destination"]) in compose()["volumes"], (
        "artifacts are not served from a named volume")
    pg_volumes = [v.split(":")[0] for v in services["postgres"]["volumes"]]
    assert pg_volumes == ["pgdata"] and "pgdata" in compose()["volumes"]


def test_ray_nodes_have_shared_memory_for_their_object_store(services):
    for name in ("ray-head", "ray-worker"):
        service = services[name]
        store = int(options(service_argv(service))["object-store-memory"])
        assert size_bytes(service["shm_size"]) > store, (
            f"{name}: shm_size {service['shm_size']} does not hold the object store ({store} B)")


def test_the_worker_scales(services):
    worker = services["ray-worker"]
    for key in ("container_name", "ports", "hostname"):
        assert key not in worker, f"ray-worker sets {key}: `--scale ray-worker=N` would clash"


def test_dependencies_wait_for_health(services):
    for name, service in services.items():
        for dependency, condition in service.get("depends_on", {}).items():
            assert condition == {"condition": "service_healthy"}, (name, dependency, condition)
            assert "healthcheck" in services[dependency], f"{dependency} has no healthcheck"


def test_the_sweep_is_one_shot_and_the_nightly_keeps_running(services):
    assert services["sweep"]["restart"] == "no"
    assert "sweep" in services["sweep"].get("profiles", []), "`up` would start a sweep every time"
    assert services["nightly"]["restart"] == "unless-stopped"
