"""The checks deploy/compose-e2e.sh makes on the running stack, from the Docker host, through
the published ports only (MLflow's REST API, Ray's job API). Standard library only.

Each subcommand prints one line (what it found) and exits 0 if the check passes, 1 if not:

  sweep URI EXPERIMENT AFTER_MS EXPECTED   the latest parent run started after AFTER_MS has
                                           EXPECTED grid points, each one FINISHED run with
                                           its curve, and the Table 1 report artifacts
  progress URI EXPERIMENT AFTER_MS         "<finished> <children>" of that parent (no check)
  nightly URI AFTER_MS                     the nightly's parent run in qlambda-nightly
  experiment-kind URI NAME...              each experiment opens on its runs in the UI
  ray-auth DASHBOARD_URL TOKEN             job submission refused without / with a wrong token
  not-postgres HOST:PORT...                no published port speaks PostgreSQL's protocol
"""

from __future__ import annotations

import json
import socket
import struct
import sys
import urllib.error
import urllib.parse
import urllib.request

CURVE = "curve/cumulative_reward"
RUN_KEY, PARENT = "qlambda.run_key", "mlflow.parentRunId"
# what every sweep's parent run carries under table1/ (jobs.table1's report)
REPORT_FILES = ("table1.md", "table1.csv", "claims.json", "report.html", "fig4a.png")
EXPERIMENT_KIND = ("mlflow.experimentKind", "custom_model_development")


class CheckFailed(Exception):
    pass


def request(url: str, body: dict | None = None, headers: dict | None = None,
            method: str | None = None, timeout: float = 30) -> tuple[int, bytes]:
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method,
                                 headers={"Content-Type": "application/json", **(headers or {})})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as error:
        return error.code, error.read()


def api(uri: str, endpoint: str, body: dict | None = None, **query) -> dict:
    url = f"{uri.rstrip('/')}/api/2.0/mlflow/{endpoint}"
    if query:
        url += "?" + urllib.parse.urlencode(query)
    status, text = request(url, body, method="POST" if body is not None else "GET")
    if status != 200:
        raise CheckFailed(f"{endpoint}: HTTP {status}: {text[:200]!r}")
    return json.loads(text or b"{}")


def experiment(uri: str, name: str) -> dict:
    url = f"{uri.rstrip('/')}/api/2.0/mlflow/experiments/get-by-name?" + urllib.parse.urlencode(
        {"experiment_name": name})
    status, text = request(url)
    if status != 200:
        raise CheckFailed(f"experiment {name!r} not found (HTTP {status})")
    return json.loads(text)["experiment"]


def runs(uri: str, experiment_id: str, after_ms: int) -> list[dict]:
    found, token = [], None
    while True:
        body = {"experiment_ids": [experiment_id], "max_results": 1000,
                "filter": f"attributes.start_time >= {after_ms}"}
        if token:
            body["page_token"] = token
        page = api(uri, "runs/search", body)
        found += page.get("runs", [])
        token = page.get("next_page_token")
        if not token:
            return found


def tags(run: dict) -> dict[str, str]:
    return {t["key"]: t["value"] for t in run.get("data", {}).get("tags", [])}


def latest_parent(uri: str, name: str, after_ms: int) -> tuple[dict, list[dict]]:
    every = runs(uri, experiment(uri, name)["experiment_id"], after_ms)
    parents = [r for r in every if PARENT not in tags(r)]
    if not parents:
        raise CheckFailed(f"no parent run in {name!r} started after {after_ms}")
    parent = max(parents, key=lambda r: int(r["info"]["start_time"]))
    pid = parent["info"]["run_id"]
    return parent, [r for r in every if tags(r).get(PARENT) == pid]


def artifact_paths(uri: str, run_id: str, path: str) -> set[str]:
    listing = api(uri, "artifacts/list", run_id=run_id, path=path)
    return {f["path"].rsplit("/", 1)[-1] for f in listing.get("files", [])}


def check_sweep(uri: str, name: str, after_ms: str, expected: str) -> str:
    parent, children = latest_parent(uri, name, int(after_ms))
    pid, expected = parent["info"]["run_id"], int(expected)
    finished: dict[str, list[dict]] = {}
    for child in children:
        if child["info"]["status"] == "FINISHED":
            finished.setdefault(tags(child).get(RUN_KEY, "?"), []).append(child)
    keys = {tags(c).get(RUN_KEY) for c in children}
    twice = {k: len(v) for k, v in finished.items() if len(v) != 1}
    if len(keys) != expected or len(finished) != expected or twice:
        raise CheckFailed(f"parent {pid}: {len(keys)} grid points, {len(finished)} FINISHED "
                          f"(expected {expected}), recorded more than once: {twice}")
    for group in finished.values():
        run_id = group[0]["info"]["run_id"]
        history = api(uri, "metrics/get-history", run_id=run_id, metric_key=CURVE)
        if len(history.get("metrics", [])) < 2:
            raise CheckFailed(f"child {run_id} has no {CURVE} curve")
    if parent["info"]["status"] != "FINISHED":
        raise CheckFailed(f"parent {pid} is {parent['info']['status']}")
    missing = set(REPORT_FILES) - artifact_paths(uri, pid, "table1")
    if missing:
        raise CheckFailed(f"parent {pid}: table1/ lacks {sorted(missing)}")
    others = len(children) - expected
    starts = sorted(int(c["info"]["start_time"]) for c in children)
    ends = sorted(int(c["info"].get("end_time") or 0) for g in finished.values() for c in g)
    return (f"parent {pid}: {expected} points, each one FINISHED run with {CURVE}, table1/ "
            f"report; {others} other child runs; first_start_ms={starts[0]} "
            f"first_end_ms={ends[0]}")


def progress(uri: str, name: str, after_ms: str) -> str:
    try:
        _, children = latest_parent(uri, name, int(after_ms))
    except CheckFailed:
        return "0 0"
    done = sum(c["info"]["status"] == "FINISHED" for c in children)
    return f"{done} {len(children)}"


def check_nightly(uri: str, after_ms: str) -> str:
    parent, children = latest_parent(uri, "qlambda-nightly", int(after_ms))
    pid, run_tags = parent["info"]["run_id"], tags(parent)
    problems = []
    if parent["info"]["status"] != "FINISHED":
        problems.append(f"status {parent['info']['status']}")
    for tag in ("qlambda.nightly", "qlambda.nightly.status"):
        if tag not in run_tags:
            problems.append(f"no tag {tag}")
    if "summary.md" not in artifact_paths(uri, pid, "nightly"):
        problems.append("no nightly/summary.md")
    if "table1.md" not in artifact_paths(uri, pid, "table1"):
        problems.append("no table1/table1.md")
    if not children or any(c["info"]["status"] != "FINISHED" for c in children):
        problems.append(f"child runs not all FINISHED ({len(children)})")
    if problems:
        raise CheckFailed(f"nightly parent {pid}: " + ", ".join(problems))
    return (f"nightly parent {pid}: {len(children)} FINISHED runs, "
            f"qlambda.nightly={run_tags['qlambda.nightly']} "
            f"status={run_tags['qlambda.nightly.status']}, nightly/summary.md, table1/")


def check_experiment_kind(uri: str, *names: str) -> str:
    key, value = EXPERIMENT_KIND
    wrong = {}
    for name in names:
        exp_tags = {t["key"]: t["value"] for t in experiment(uri, name).get("tags", [])}
        if exp_tags.get(key) != value:
            wrong[name] = exp_tags.get(key)
    if wrong:
        raise CheckFailed(f"{key} is not {value} on {wrong}")
    return f"{', '.join(names)}: {key}={value}"


def check_ray_auth(dashboard: str, token: str) -> str:
    url = f"{dashboard.rstrip('/')}/api/jobs/"
    job = {"entrypoint": "echo must-not-run"}
    without, _ = request(url, job, method="POST")
    wrong, _ = request(url, job, headers={"Authorization": "Bearer " + "0" * 64}, method="POST")
    listing, _ = request(url, headers={"Authorization": f"Bearer {token}"})
    if without not in (401, 403) or wrong not in (401, 403) or listing != 200:
        raise CheckFailed(f"POST /api/jobs/: no token HTTP {without}, wrong token HTTP {wrong}; "
                          f"GET with the token HTTP {listing}")
    return (f"job submission: no token HTTP {without}, wrong token HTTP {wrong} (refused); "
            f"with the token, listing jobs HTTP {listing}")


def speaks_postgres(host: str, port: int) -> bool:
    """A PostgreSQL server answers an SSLRequest with one byte, S or N."""
    try:
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(struct.pack("!ii", 8, 80877103))
            sock.settimeout(5)
            reply = sock.recv(16)
    except OSError:
        return False
    return reply in (b"S", b"N")


def check_not_postgres(*addresses: str) -> str:
    talking = [a for a in addresses
               if speaks_postgres(a.rsplit(":", 1)[0], int(a.rsplit(":", 1)[1]))]
    if talking:
        raise CheckFailed(f"PostgreSQL answers on {talking}")
    return f"no PostgreSQL on {', '.join(addresses)}"


COMMANDS = {"sweep": check_sweep, "progress": progress, "nightly": check_nightly,
            "experiment-kind": check_experiment_kind, "ray-auth": check_ray_auth,
            "not-postgres": check_not_postgres}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        print(COMMANDS[argv[0]](*argv[1:]))
    except (CheckFailed, OSError, KeyError, ValueError) as error:
        print(f"{type(error).__name__}: {error}" if not isinstance(error, CheckFailed)
              else str(error))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
