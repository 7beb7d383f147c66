"""Reading docker-compose.yml the way `docker compose` does, for the deployment tests.

Compose interpolates ${VAR}, ${VAR:-default}, ${VAR-default}, ${VAR:?error} and $$ from the
environment and .env; the tests interpolate from .env.example (with its empty secrets
filled in), so what they check is what a user who followed .env.example gets.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parent.parent
COMPOSE_FILE = REPO / "docker-compose.yml"
ENV_EXAMPLE = REPO / ".env.example"
IMAGE_APP_DIR = "/app"  # WORKDIR of the Dockerfile: where the repo lives in the image
TEST_SECRETS = {"POSTGRES_PASSWORD": "pw-for-tests", "RAY_AUTH_TOKEN": "0" * 64}

_VAR = re.compile(r"\$(?:\$|\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<op>:?[-?])?(?P<arg>[^}]*)\}"
                  r"|(?P<bare>[A-Za-z_][A-Za-z0-9_]*))")


class InterpolationError(ValueError):
    pass


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's variable substitution (the subset of the spec this project uses)."""

    def replace(match: re.Match) -> str:
        if match.group(0) == "$$":
            return "$"
        name = match.group("name") or match.group("bare")
        op, arg = match.group("op"), match.group("arg") or ""
        value = env.get(name)
        empty = value is None or (value == "" and op is not None and op.startswith(":"))
        if op in (":-", "-"):
            return arg if (value is None if op == "-" else empty) else value
        if op in (":?", "?"):
            if value is None if op == "?" else empty:
                raise InterpolationError(f"{name}: {arg or 'required'}")
            return value
        return value or ""

    return _VAR.sub(replace, text)


def parse_dotenv(path: Path) -> dict[str, str]:
    """KEY=VALUE lines, # comments, optional single or double quotes (compose's .env)."""
    env = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}: not KEY=VALUE: {line!r}"
        value = value.strip()
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
            value = value[1:-1]
        env[key.strip()] = value
    return env


def example_env() -> dict[str, str]:
    """.env.example as a user fills it in: the documented values, the secrets set."""
    env = parse_dotenv(ENV_EXAMPLE)
    env.update(TEST_SECRETS)
    return env


def raw_compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE_FILE.read_text())


def _walk(node: Any, env: dict[str, str]) -> Any:
    if isinstance(node, str):
        return interpolate(node, env)
    if isinstance(node, list):
        return [_walk(item, env) for item in node]
    if isinstance(node, dict):
        return {key: _walk(value, env) for key, value in node.items()}
    return node


def compose(env: dict[str, str] | None = None) -> dict[str, Any]:
    """docker-compose.yml with YAML anchors merged and variables interpolated."""
    return _walk(raw_compose(), example_env() if env is None else env)


def referenced_variables() -> set[str]:
    """Every variable docker-compose.yml interpolates."""
    text = COMPOSE_FILE.read_text()
    return {m.group("name") or m.group("bare") for m in _VAR.finditer(text)
            if m.group(0) != "$$"}


def argv(value: str | list[str] | None) -> list[str]:
    if value is None:
        return []
    return shlex.split(value) if isinstance(value, str) else [str(v) for v in value]


def service_argv(service: dict[str, Any]) -> list[str]:
    """What the container runs: entrypoint + command (the image's CMD is never relied on)."""
    return argv(service.get("entrypoint")) + argv(service.get("command"))


def healthcheck_argv(service: dict[str, Any]) -> list[str]:
    test = service.get("healthcheck", {}).get("test", [])
    if isinstance(test, str):
        return shlex.split(test)
    if test and test[0] == "CMD":
        return list(test[1:])
    if test and test[0] == "CMD-SHELL":
        return ["sh", "-c", test[1]]
    return list(test)


def in_repo(path_in_image: str) -> Path:
    """The repo file that lands at ``path_in_image`` (``COPY . /app``)."""
    assert path_in_image.startswith(IMAGE_APP_DIR + "/"), path_in_image
    return REPO / path_in_image[len(IMAGE_APP_DIR) + 1:]


def options(args: list[str]) -> dict[str, str]:
    """``--name=value`` / ``--name value`` / ``--flag`` of a command line, by name."""
    out, i = {}, 0
    while i < len(args):
        arg = args[i]
        if arg == "--":
            break
        if arg.startswith("--"):
            name, sep, value = arg[2:].partition("=")
            if not sep and i + 1 < len(args) and not args[i + 1].startswith("--"):
                value, i = args[i + 1], i + 1
            out[name] = value
        i += 1
    return out


def published_ports(service: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(host_ip, published, target) of every published port; host_ip "" means all interfaces."""
    out = []
    for port in service.get("ports", []):
        if isinstance(port, dict):
            out.append((str(port.get("host_ip", "")), str(port.get("published", "")),
                        str(port["target"])))
            continue
        spec = str(port).split("/")[0]
        if spec.startswith("["):  # [::1]:5000:5000
            host, _, rest = spec[1:].partition("]:")
            published, _, target = rest.rpartition(":")
        else:
            parts = spec.split(":")
            host = parts[0] if len(parts) == 3 else ""
            published = parts[-2] if len(parts) >= 2 else ""
            target = parts[-1]
        out.append((host, published, target))
    return out


def size_bytes(text: str | int) -> int:
    """Compose's byte values: 2gb, 512m, 1000000000."""
    match = re.fullmatch(r"(\d+)\s*([kmg]?)b?", str(text).strip().lower())
    assert match, f"not a byte size: {text!r}"
    return int(match.group(1)) * 1024 ** " kmg".index(match.group(2) or " ")


RECORDING_RAY = """#!{python}
import json, sys
print("RAY-ARGV " + json.dumps(sys.argv[1:]))
"""


def run_with_recording_ray(script: Path, args: list[str], env: dict[str, str], tmp_path: Path
                           ) -> tuple[list[str], subprocess.CompletedProcess]:
    """Run a deploy script with a `ray` on PATH that only records its arguments.

    Returns the arguments `ray` got (empty if it was not called) and the finished process.
    """
    bin_dir = tmp_path / "recording-bin"
    bin_dir.mkdir(exist_ok=True)
    ray = bin_dir / "ray"
    ray.write_text(RECORDING_RAY.format(python=sys.executable))
    ray.chmod(0o755)
    full_env = {"PATH": f"{bin_dir}:{os.environ['PATH']}", "HOME": str(tmp_path), **env}
    result = subprocess.run([str(script), *args], env=full_env, capture_output=True,
                            text=True, timeout=30)
    recorded = [json.loads(line[len("RAY-ARGV "):]) for line in result.stdout.splitlines()
                if line.startswith("RAY-ARGV ")]
    return (recorded[0] if recorded else []), result


def job_entrypoint(ray_args: list[str]) -> list[str]:
    """The command a `ray job submit ... -- CMD` runs on the cluster."""
    assert ray_args[:2] == ["job", "submit"], f"not a job submission: {ray_args}"
    return ray_args[ray_args.index("--") + 1:]


# --- servers started by the tests: loopback, free ports, stopped by PID -------------------


def free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Service:
    """A server process in a session of its own, logging to a file.

    ``stop`` signals the PID we started, then kills whatever is left in its session (whose
    id is that same PID): a `ray start --block` or an `mlflow server` leaves children.
    """

    def __init__(self, name: str, args: list[str], env: dict[str, str], log_dir: Path,
                 cwd: Path | None = None, user: str | None = None, stop_signal: int = 15):
        self.name, self.args, self.stop_signal = name, args, stop_signal
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
        as_user = {"user": user, "group": user, "extra_groups": []} if user else {}
        self.proc = subprocess.Popen(args, env=env, cwd=cwd, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True,
                                     **as_user)

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, lines: int = 40) -> str:
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def stop(self, timeout: float = 30) -> None:
        import signal

        if self.alive:
            os.kill(self.proc.pid, self.stop_signal)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._log.close()


def wait_until(check, what: str, service: Service, timeout: float) -> None:
    """Poll ``check()`` until it is true; fail with the service's log if it died or hung."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not service.alive:
            raise AssertionError(f"{service.name} exited ({service.proc.returncode}) before "
                                 f"{what}:\n{service.log_tail()}")
        try:
            if check():
                return
        except Exception:  # noqa: BLE001, S110 - not up yet
            pass
        time.sleep(0.5)
    raise AssertionError(f"{service.name}: {what} within {timeout:.0f} s failed:\n"
                         f"{service.log_tail()}")


def replace_options(args: list[str], **values: str) -> list[str]:
    """``args`` with the given ``--name=value`` options changed; each must be present, so a
    test that adapts a compose command to this machine keeps every other flag as it is."""
    out, seen = [], set()
    for arg in args:
        name = arg[2:].partition("=")[0].replace("-", "_")
        if arg.startswith("--") and name in values:
            out.append(f"--{arg[2:].partition('=')[0]}={values[name]}")
            seen.add(name)
        else:
            out.append(arg)
    missing = set(values) - seen
    assert not missing, f"the compose command has no option {missing}: {args}"
    return out
