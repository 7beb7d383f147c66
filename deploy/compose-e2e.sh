#!/usr/bin/env bash
# The deployment for real: build the image, bring the compose stack up on this Docker host,
# run sweeps and a nightly through it, check what the README promises, tear it all down.
#
#   deploy/compose-e2e.sh                 # base image built from Debian (debootstrap) if absent
#   BASE_IMAGE=python:3.11-slim deploy/compose-e2e.sh   # or any Debian bookworm image
#
# One line per check, "PASS|FAIL <name> (<seconds> s): <detail>"; exit 0 only if all pass.
# Needs root for dockerd/apt when Docker is missing: it installs docker.io, docker-compose
# and debootstrap with apt-get and starts dockerd itself (and stops the dockerd it started).
# No Docker engine: one line saying so, exit 1; exit 0 instead when CI_ALLOW_NO_DOCKER=1.
#
# Settings (environment):
#   BASE_IMAGE           base of the images (default: qlambda-e2e-base:bookworm, made here once
#                        from Debian's packages with debootstrap, then reused)
#   POSTGRES_IMAGE       PostgreSQL 15 image (default: qlambda-e2e-postgres:15, built here
#                        from BASE_IMAGE with Debian's postgresql-15: no registry is needed)
#   QLAMBDA_E2E_CACHE    where the wheelhouse is kept between runs (/tmp/qlambda-e2e-cache)
#   QLAMBDA_E2E_SOURCE   what is built: "worktree" (default: the checkout as it is, tracked and
#                        untracked files git does not ignore) or a commit (HEAD, a tag, ...)
#   QLAMBDA_E2E_KEEP=1   leave the temporary project directory (logs, .env) behind
#   QLAMBDA_E2E_START_S  the first run of the first sweep must end within this many seconds of
#                        its submission (default 45): workers load the image's kernels
#
# It works on a copy of the checkout in a temporary directory (with its own .env of fresh
# secrets, never in the checkout), as compose project qlambda-e2e, on free loopback ports,
# with `docker-compose` (compose v1, 1.29; Debian's) or `docker compose` if that is there.
set -uo pipefail

REPO="$(cd "$(dirname "$0")/.." && pwd)"
PROJECT=qlambda-e2e
IMAGE_TAG=e2e
CACHE="${QLAMBDA_E2E_CACHE:-/tmp/qlambda-e2e-cache}"
START_LIMIT_S="${QLAMBDA_E2E_START_S:-45}"
SOURCE="${QLAMBDA_E2E_SOURCE:-worktree}"
SMOKE_POINTS=6  # experiment=smoke: 2 mazes x 3 systems x 1 seed
# The second sweep: another grid (seeds 1-3, longer runs), long enough to kill a worker in it.
KILL_SWEEP=(experiment=smoke "seeds=[1,2,3]" run.steps=2000000 run.monitor_every=20000)
KILL_POINTS=18
export DOCKER_BUILDKIT=0 COMPOSE_DOCKER_CLI_BUILD=0  # the classic builder: no buildx needed
started_at=$(date +%s.%N)
failures=0
WORK=""
DOCKERD_PID=""

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.1f", b - a }'; }
now_ms() { date +%s%3N; }

# report NAME STATUS(0=pass) START DETAIL
report() {
    local name="$1" status="$2" t0="$3" detail="${4:-}"
    if [ "$status" -eq 0 ]; then
        echo "PASS $name ($(elapsed "$t0") s)${detail:+: $detail}"
    else
        echo "FAIL $name ($(elapsed "$t0") s)${detail:+: $detail}"
        failures=$((failures + 1))
    fi
}

# check NAME COMMAND...: run it, its last output line is the detail
check() {
    local name="$1" t0 out status
    shift
    t0=$(now)
    out=$("$@" 2>&1)
    status=$?
    report "$name" "$status" "$t0" "$(printf '%s\n' "$out" | tail -n 1)"
    return "$status"
}

dc() { "${COMPOSE[@]}" --project-name "$PROJECT" --project-directory "$WORK/project" \
           --file "$WORK/project/docker-compose.yml" --env-file "$WORK/project/.env" "$@"; }

py() { "$PYTHON" "$WORK/project/deploy/e2e/check_stack.py" "$@"; }

teardown() {
    local t0 left
    trap - EXIT INT TERM
    if [ -n "$WORK" ] && [ -f "$WORK/project/.env" ] && [ "${#COMPOSE[@]}" -gt 0 ]; then
        t0=$(now)
        dc --profile sweep down --volumes --remove-orphans --timeout 20 >"$WORK/down.log" 2>&1
        left=$(docker ps -aq --filter "label=com.docker.compose.project=$PROJECT" | wc -l)
        left_v=$(docker volume ls -q --filter "label=com.docker.compose.project=$PROJECT" | wc -l)
        [ "$left" -eq 0 ] && [ "$left_v" -eq 0 ]
        report "teardown (containers, network, volumes)" $? "$t0" \
            "$left containers, $left_v volumes of project $PROJECT left"
    fi
    if [ -n "$DOCKERD_PID" ]; then
        kill "$DOCKERD_PID" 2>/dev/null && wait "$DOCKERD_PID" 2>/dev/null
    fi
    if [ -n "$WORK" ] && [ "${QLAMBDA_E2E_KEEP:-0}" != 1 ]; then
        rm -rf "$WORK"
    elif [ -n "$WORK" ]; then
        echo "kept $WORK (logs, .env)"
    fi
    echo "$([ "$failures" -eq 0 ] && echo PASS || echo FAIL) compose-e2e: $failures failed" \
         "($(elapsed "$started_at") s in all)"
    exit $((failures > 0 ? 1 : 0))
}
COMPOSE=()

# --- a Docker engine ------------------------------------------------------------------------
install_missing() {
    local missing=()
    command -v dockerd >/dev/null || missing+=(docker.io)
    command -v docker-compose >/dev/null || docker compose version >/dev/null 2>&1 \
        || missing+=(docker-compose)
    command -v debootstrap >/dev/null || [ -n "${BASE_IMAGE:-}" ] || missing+=(debootstrap)
    [ "${#missing[@]}" -eq 0 ] && return 0
    [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null || return 1
    apt-get update -qq >/dev/null 2>&1
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        "${missing[@]}" >/dev/null 2>&1
}

docker_up() {
    docker info >/dev/null 2>&1 && return 0
    install_missing || true
    docker info >/dev/null 2>&1 && return 0
    command -v dockerd >/dev/null && [ "$(id -u)" = 0 ] || return 1
    mkdir -p "$CACHE"
    dockerd >"$CACHE/dockerd.log" 2>&1 &
    DOCKERD_PID=$!
    for _ in $(seq 60); do
        docker info >/dev/null 2>&1 && return 0
        kill -0 "$DOCKERD_PID" 2>/dev/null || break
        sleep 0.5
    done
    kill "$DOCKERD_PID" 2>/dev/null
    DOCKERD_PID=""
    return 1
}

t0=$(now)
if ! docker_up; then
    why="$(tail -n 1 "$CACHE/dockerd.log" 2>/dev/null)"
    if [ "${CI_ALLOW_NO_DOCKER:-0}" = 1 ]; then
        echo "SKIP compose-e2e: no Docker engine could be started${why:+ ($why)}; CI_ALLOW_NO_DOCKER=1"
        exit 0
    fi
    echo "FAIL compose-e2e: no Docker engine could be started${why:+ ($why)} (CI_ALLOW_NO_DOCKER=1 to go on without)"
    exit 1
fi
if docker compose version >/dev/null 2>&1; then
    COMPOSE=(docker compose)
elif command -v docker-compose >/dev/null; then
    COMPOSE=(docker-compose)
else
    report "docker engine and compose" 1 "$t0" "no docker-compose and no docker compose"
    exit 1
fi
PYTHON="$(command -v python3 || command -v python)"
report "docker engine and compose" 0 "$t0" \
    "$(docker version --format 'engine {{.Server.Version}}' 2>/dev/null), $("${COMPOSE[@]}" version --short 2>/dev/null | head -n 1)"

WORK="$(mktemp -d /tmp/qlambda-e2e.XXXXXX)"
trap teardown EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# --- images -------------------------------------------------------------------------------
apt_mirror() {  # the Debian mirror this machine's apt uses
    local uri
    uri=$(grep -hsE '^(URIs:|deb )' /etc/apt/sources.list /etc/apt/sources.list.d/*.sources \
              /etc/apt/sources.list.d/*.list 2>/dev/null | grep -v security \
          | grep -oE 'https?://[^ ]+/debian/?' | head -n 1)
    echo "${uri:-http://deb.debian.org/debian}"
}

build_base() {
    local rootfs="$WORK/rootfs"
    docker image inspect "$BASE_IMAGE" >/dev/null 2>&1 && { echo "cached: $BASE_IMAGE"; return 0; }
    command -v debootstrap >/dev/null || { echo "no debootstrap (apt-get install debootstrap)"; return 1; }
    debootstrap --variant=minbase bookworm "$rootfs" "$(apt_mirror)" >"$WORK/debootstrap.log" 2>&1 \
        || { tail -n 3 "$WORK/debootstrap.log"; return 1; }
    tar -C "$rootfs" -c . | docker import - "$BASE_IMAGE" >/dev/null || return 1
    rm -rf "$rootfs"
    echo "built $BASE_IMAGE from Debian bookworm ($(apt_mirror))"
}

copy_project() {  # the checkout's files (tracked and untracked, not ignored), or a commit's
    mkdir -p "$WORK/project"
    if [ "$SOURCE" = worktree ]; then
        (cd "$REPO" && git ls-files -z --cached --others --exclude-standard \
            | tar --null -T - --ignore-failed-read -cf - 2>/dev/null) | tar -C "$WORK/project" -xf -
    else
        git -C "$REPO" archive "$SOURCE" | tar -C "$WORK/project" -xf -
    fi
    [ -f "$WORK/project/Dockerfile" ] || { echo "no Dockerfile in the copy"; return 1; }
    # the layer cache keys COPY on file modes too: make them independent of umask and source
    chmod -R u=rwX,go=rX "$WORK/project"
    if [ "$SOURCE" = worktree ]; then
        echo "$(git -C "$REPO" rev-parse --short HEAD) + working tree"
    else
        echo "$(git -C "$REPO" rev-parse --short "$SOURCE") ($SOURCE)"
    fi
}

wheelhouse() {  # the image's wheels, built on this host (the containers reach no index)
    local deps key dir
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
        || { echo "$PYTHON is not Python 3.11, the image's"; return 1; }
    deps=$("$PYTHON" -c "import tomllib; print('\n'.join(tomllib.load(open('$WORK/project/pyproject.toml', 'rb'))['project']['dependencies']))") || return 1
    key=$( (printf '%s\n' "$deps"; cat "$WORK/project/constraints.txt") | sha256sum | cut -c1-16)
    dir="$CACHE/wheelhouse-$key"
    if [ ! -f "$dir/.complete" ]; then
        rm -rf "$dir" && mkdir -p "$dir"
        printf '%s\n' "$deps" > "$dir/requirements.txt"
        "$PYTHON" -m pip wheel -q -c "$WORK/project/constraints.txt" -r "$dir/requirements.txt" \
            psycopg2-binary 'setuptools>=68' -w "$dir" >"$WORK/wheels.log" 2>&1 \
            || { tail -n 3 "$WORK/wheels.log"; return 1; }
        touch "$dir/.complete"
    fi
    cp -l "$dir"/*.whl "$WORK/project/deploy/wheelhouse/" 2>/dev/null || cp "$dir"/*.whl "$WORK/project/deploy/wheelhouse/"
    echo "$(ls "$dir"/*.whl | wc -l) wheels ($dir)"
}

build_images() {
    local log="$WORK/build.log"
    docker build --build-arg "BASE_IMAGE=$BASE_IMAGE" -t "$POSTGRES_IMAGE" \
        -f "$WORK/project/deploy/e2e/postgres.Dockerfile" "$WORK/project/deploy/e2e" >"$log" 2>&1 \
        || { tail -n 5 "$log"; return 1; }
    docker build --build-arg "BASE_IMAGE=$BASE_IMAGE" \
        --build-arg "GIT_COMMIT=$COMMIT" \
        -t "qlambda:$IMAGE_TAG" "$WORK/project" >>"$log" 2>&1 || { tail -n 5 "$log"; return 1; }
    echo "qlambda:$IMAGE_TAG and $POSTGRES_IMAGE from $BASE_IMAGE;" \
         "$(grep -c 'Using cache' "$log") steps from the layer cache," \
         "$(grep -c '^ ---> Running in' "$log") run"
}

COMMIT=$(git -C "$REPO" rev-parse "$([ "$SOURCE" = worktree ] && echo HEAD || echo "$SOURCE")")
BASE_IMAGE="${BASE_IMAGE:-qlambda-e2e-base:bookworm}"
POSTGRES_IMAGE="${POSTGRES_IMAGE:-qlambda-e2e-postgres:15}"
check "base image" build_base || exit 1
check "project copy" copy_project || exit 1
check "wheelhouse" wheelhouse || exit 1
check "image build" build_images || exit 1

# --- .env with fresh secrets, free loopback ports -------------------------------------------
free_port() { "$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
MLFLOW_PORT=$(free_port)
RAY_PORT=$(free_port)
while [ "$RAY_PORT" = "$MLFLOW_PORT" ]; do RAY_PORT=$(free_port); done
RAY_AUTH_TOKEN=$("$PYTHON" -c 'import secrets; print(secrets.token_hex(32))')
umask 077
{
    sed -E -e '/^(POSTGRES_PASSWORD|RAY_AUTH_TOKEN|MLFLOW_PORT|RAY_DASHBOARD_PORT|COMPOSE_PROJECT_NAME|BASE_IMAGE|POSTGRES_IMAGE|QLAMBDA_IMAGE_TAG|GIT_COMMIT|NIGHTLY_OVERRIDES)=/d' \
        "$WORK/project/.env.example"
    echo "POSTGRES_PASSWORD=$("$PYTHON" -c 'import secrets; print(secrets.token_hex(32))')"
    echo "RAY_AUTH_TOKEN=$RAY_AUTH_TOKEN"
    echo "MLFLOW_PORT=$MLFLOW_PORT"
    echo "RAY_DASHBOARD_PORT=$RAY_PORT"
    echo "COMPOSE_PROJECT_NAME=$PROJECT"
    echo "BASE_IMAGE=$BASE_IMAGE"
    echo "POSTGRES_IMAGE=$POSTGRES_IMAGE"
    echo "QLAMBDA_IMAGE_TAG=$IMAGE_TAG"
    echo "GIT_COMMIT=$COMMIT"
    echo "NIGHTLY_OVERRIDES=\"experiment=smoke\""
} > "$WORK/project/.env"
umask 022
MLFLOW="http://127.0.0.1:$MLFLOW_PORT"
DASHBOARD="http://127.0.0.1:$RAY_PORT"

# --- up -----------------------------------------------------------------------------------
ray_workers_alive() {  # the head's node table through the dashboard (with the token)
    "$PYTHON" - "$DASHBOARD" "$RAY_AUTH_TOKEN" "$1" <<'EOF'
import json, sys, urllib.request
url, token, want = sys.argv[1] + "/nodes?view=summary", sys.argv[2], int(sys.argv[3])
req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
try:
    with urllib.request.urlopen(req, timeout=10) as response:
        nodes = json.load(response)["data"]["summary"]
except Exception as error:
    print(f"dashboard: {error}"); sys.exit(1)
alive = [n for n in nodes if n.get("raylet", {}).get("state") == "ALIVE"
         and not n.get("raylet", {}).get("isHeadNode")]
print(f"{len(alive)} worker nodes alive"); sys.exit(0 if len(alive) >= want else 1)
EOF
}

stack_up() {
    dc up -d --no-build --scale ray-worker=2 postgres mlflow ray-head ray-worker nightly \
        >"$WORK/up.log" 2>&1 || { tail -n 5 "$WORK/up.log"; return 1; }
    local out
    for _ in $(seq 120); do
        out=$(ray_workers_alive 2) && curl_ok "$MLFLOW/health" && { echo "$out; mlflow healthy"; return 0; }
        sleep 1
    done
    echo "not ready after 120 s: $out"; return 1
}
curl_ok() { "$PYTHON" -c 'import sys, urllib.request; urllib.request.urlopen(sys.argv[1], timeout=5)' "$1" 2>/dev/null; }

if ! check "stack up (postgres, mlflow, ray-head, 2 ray-workers, nightly)" stack_up; then
    dc logs --no-color --tail 30 >"$WORK/logs.txt" 2>&1; tail -n 30 "$WORK/logs.txt"
    exit 1
fi

# --- sweep 1: the README's smoke sweep ------------------------------------------------------
t_submit_ms=$(now_ms)
t0=$(now)
dc run --rm sweep experiment=smoke >"$WORK/sweep1.log" 2>&1 </dev/null
status=$?
report "sweep 1: docker-compose run --rm sweep experiment=smoke" "$status" "$t0" \
    "exit $status$( [ "$status" -ne 0 ] && printf '; %s' "$(tail -n 3 "$WORK/sweep1.log" | tr '\n' ' ')")"
check "sweep 1: every grid point one FINISHED run, curves, Table 1 report (REST)" \
    py sweep "$MLFLOW" qlambda "$t_submit_ms" "$SMOKE_POINTS"
sweep1_detail=$(py sweep "$MLFLOW" qlambda "$t_submit_ms" "$SMOKE_POINTS")

kernels_loaded() {
    local first_end compiles
    compiles=$(grep -ci 'compiling kernels' "$WORK/sweep1.log")
    first_end=$(printf '%s\n' "$sweep1_detail" | grep -oE 'first_end_ms=[0-9]+' | cut -d= -f2)
    [ -n "$first_end" ] || { echo "no FINISHED run to time"; return 1; }
    local seconds
    seconds=$(awk -v a="$t_submit_ms" -v b="$first_end" 'BEGIN { printf "%.1f", (b - a) / 1000 }')
    echo "first run FINISHED ${seconds} s after submission (limit $START_LIMIT_S s); $compiles 'compiling kernels' lines"
    [ "$compiles" -eq 0 ] && awk -v s="$seconds" -v l="$START_LIMIT_S" 'BEGIN { exit !(s <= l) }'
}
check "kernels from the image: no compile at run time" kernels_loaded

# --- sweep 2: a ray-worker killed in the middle ----------------------------------------------
sweep_with_a_kill() {
    local after_ms victim done_total pid status
    after_ms=$(now_ms)
    dc run --rm sweep "${KILL_SWEEP[@]}" >"$WORK/sweep2.log" 2>&1 </dev/null &
    pid=$!
    victim=$(dc ps -q ray-worker | head -n 1)
    for _ in $(seq 600); do  # until the first of its runs is FINISHED
        done_total=$(py progress "$MLFLOW" qlambda "$after_ms")
        [ "${done_total%% *}" -ge 1 ] && break
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.2
    done
    if ! kill -0 "$pid" 2>/dev/null; then
        wait "$pid"; echo "the sweep ended before a worker could be killed ($done_total)"; return 1
    fi
    docker kill "$victim" >/dev/null || { echo "docker kill $victim failed"; return 1; }
    local killed_at="killed ${victim:0:12} with ${done_total%% *} of ${done_total##* } claimed runs FINISHED"
    wait "$pid"
    status=$?
    [ "$status" -eq 0 ] || { echo "sweep exit $status: $(tail -n 2 "$WORK/sweep2.log" | tr '\n' ' ')"; return 1; }
    local out
    out=$(py sweep "$MLFLOW" qlambda "$after_ms" "$KILL_POINTS")
    status=$?
    echo "$killed_at; $out"
    return "$status"
}
check "sweep 2: docker kill of a ray-worker mid-sweep, every point recorded once" sweep_with_a_kill

# --- the nightly, triggered by hand -----------------------------------------------------------
nightly_by_hand() {
    local after_ms status
    after_ms=$(now_ms)
    dc exec -T nightly /app/deploy/nightly-job.sh >"$WORK/nightly.log" 2>&1 </dev/null
    status=$?
    [ "$status" -eq 0 ] || { echo "nightly-job.sh exit $status: $(tail -n 2 "$WORK/nightly.log" | tr '\n' ' ')"; return 1; }
    py nightly "$MLFLOW" "$after_ms"
}
check "nightly by hand: docker-compose exec nightly /app/deploy/nightly-job.sh" nightly_by_hand
check "experiments tagged mlflow.experimentKind=custom_model_development" \
    py experiment-kind "$MLFLOW" qlambda qlambda-nightly

# --- security -------------------------------------------------------------------------------
published() {  # every published port of the project: "service host_ip:host_port->port"
    local id
    for id in $(docker ps -q --filter "label=com.docker.compose.project=$PROJECT"); do
        docker inspect --format '{{index .Config.Labels "com.docker.compose.service"}}{{range $p, $b := .NetworkSettings.Ports}}{{range $b}} {{.HostIp}}:{{.HostPort}}->{{$p}}{{end}}{{end}}' "$id"
    done | awk 'NF > 1 { for (i = 2; i <= NF; i++) print $1, $i }' | sort
}
only_two_ports() {
    local got want
    got=$(published)
    want=$(printf 'mlflow 127.0.0.1:%s->5000/tcp\nray-head 127.0.0.1:%s->8265/tcp\n' "$MLFLOW_PORT" "$RAY_PORT" | sort)
    echo "published: $(printf '%s' "$got" | tr '\n' ',')"
    [ "$got" = "$want" ]
}
check "security: only MLflow and the Ray dashboard published, on 127.0.0.1 only" only_two_ports
check "security: Ray job submission without the token is refused" py ray-auth "$DASHBOARD" "$RAY_AUTH_TOKEN"
postgres_unpublished() {
    local ports
    ports=$(published | awk '$1 == "postgres"' | wc -l)
    [ "$ports" -eq 0 ] || { echo "postgres publishes $ports ports"; return 1; }
    local out status
    out=$(py not-postgres "127.0.0.1:$MLFLOW_PORT" "127.0.0.1:$RAY_PORT")
    status=$?
    echo "postgres publishes nothing; $out"
    return "$status"
}
check "security: PostgreSQL reachable from no published port" postgres_unpublished

exit 0  # the EXIT trap tears down and prints the total
