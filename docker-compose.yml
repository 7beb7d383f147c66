# qlambda on one Docker host: a Ray cluster, an MLflow tracking server on PostgreSQL, a
# one-shot sweep and a scheduled nightly reproduction.
#
#   cp .env.example .env          # then fill in POSTGRES_PASSWORD and RAY_AUTH_TOKEN
#   docker compose up -d --build  # postgres, mlflow, ray-head, ray-worker, nightly
#   docker compose up -d --scale ray-worker=4
#   docker compose run --rm sweep                     # Table 1 (experiment=table1)
#   docker compose run --rm sweep experiment=smoke    # any jobs.sweep overrides
#   docker compose exec nightly /app/deploy/nightly-job.sh   # a nightly, now
# `docker-compose` (compose v1, 1.29) reads this file too: it has no top-level `name:` for
# that reason (the project is named by COMPOSE_PROJECT_NAME in .env). docs/deployment.md
# has the whole procedure; deploy/compose-e2e.sh runs it on a real Docker engine.
#
# MLflow UI: http://127.0.0.1:${MLFLOW_PORT}, Ray dashboard: http://127.0.0.1:${RAY_DASHBOARD_PORT}
# (it asks for RAY_AUTH_TOKEN). Nothing else is published, and both bind 127.0.0.1 only.
# Sweeps and nightlies are Ray jobs: their drivers run on ray-head, their logs stay in the
# dashboard, and the submitting container streams them and exits with the job's status.

x-qlambda: &qlambda
  image: qlambda:${QLAMBDA_IMAGE_TAG:-0.1.0}
  build:
    context: .
    args:
      # The base: python:3.11-slim, or any Debian bookworm image (see the Dockerfile).
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
      # Must equal the ray pin in constraints.txt (the Dockerfile checks at build time,
      # tests/test_compose.py checks in CI).
      RAY_VERSION: "2.61.0"
      # The image has no .git: runs record this commit (GIT_COMMIT=$(git rev-parse HEAD)).
      GIT_COMMIT: ${GIT_COMMIT:-unknown}
  init: true  # reap Ray's and cron's children; forward SIGTERM
  restart: unless-stopped

x-ray-env: &ray-env
  RAY_AUTH_MODE: token
  RAY_AUTH_TOKEN: ${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN in .env (see .env.example)}
  RAY_USAGE_STATS_ENABLED: "0"

x-client-env: &client-env
  <<: *ray-env
  RAY_API_SERVER_ADDRESS: http://ray-head:8265
  MLFLOW_TRACKING_URI: http://mlflow:5000

services:
  postgres:
    # The major version the wiring test runs against; POSTGRES_IMAGE may name another build
    # of it (deploy/compose-e2e.sh builds one from Debian's packages).
    image: ${POSTGRES_IMAGE:-postgres:15-bookworm}
    environment:
      POSTGRES_USER: mlflow
      POSTGRES_DB: mlflow
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see .env.example)}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "--username", "mlflow", "--dbname", "mlflow"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 10s
    restart: unless-stopped

  mlflow:
    <<: *qlambda
    command:
      - mlflow
      - server
      - --host=0.0.0.0
      - --port=5000
      - --workers=1
      # No password in the URI: libpq reads PGPASSWORD, so no escaping and nothing in `ps`.
      # The driver is named: SQLAlchemy 2.1 would pick psycopg 3, which is not installed.
      - --backend-store-uri=postgresql+psycopg2://mlflow@postgres:5432/mlflow
      - --serve-artifacts
      - --artifacts-destination=/mlartifacts
      # Host headers the server answers: the compose service name (sweeps, nightlies,
      # Ray jobs) and the loopback names a browser on the Docker host uses.
      - --allowed-hosts=mlflow,mlflow:*,localhost,localhost:*,127.0.0.1,127.0.0.1:*
    environment:
      PGPASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env (see .env.example)}
      MLFLOW_SERVER_ENABLE_JOB_EXECUTION: "false"  # no job runner: lighter, nothing to run
    volumes:
      - mlartifacts:/mlartifacts
    ports:
      - "127.0.0.1:${MLFLOW_PORT:-5000}:5000"
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "http://localhost:5000/health"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 30s  # first start migrates the schema

  ray-head:
    <<: *qlambda
    command:
      - ray
      - start
      - --head
      - --block
      - --port=6379
      - --dashboard-host=0.0.0.0
      - --dashboard-port=8265
      # The head keeps the GCS, the dashboard and the job drivers; the learners run on
      # ray-worker containers, one actor per CPU.
      - --num-cpus=0
      - --object-store-memory=${RAY_OBJECT_STORE_MEMORY:-1000000000}
      - --disable-usage-stats
    environment:
      <<: *ray-env
      MLFLOW_TRACKING_URI: http://mlflow:5000
    shm_size: ${RAY_SHM_SIZE:-2gb}  # the object store lives in /dev/shm: keep it larger
    volumes:
      # Ray jobs run in /app: their tracking.store_dir holds the result spool (results the
      # server has not taken yet) and the nightly's report files; keep them across restarts.
      - head-runs:/app/qlambda-runs
    ports:
      - "127.0.0.1:${RAY_DASHBOARD_PORT:-8265}:8265"
    healthcheck:
      # /api/gcs_healthz answers without the token; everything else needs it
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "http://localhost:8265/api/gcs_healthz"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 20s

  ray-worker:  # docker compose up -d --scale ray-worker=N
    <<: *qlambda
    command:
      - ray
      - start
      - --address=ray-head:6379
      - --block
      - --object-store-memory=${RAY_OBJECT_STORE_MEMORY:-1000000000}
      - --disable-usage-stats
    environment:
      <<: *ray-env
    shm_size: ${RAY_SHM_SIZE:-2gb}
    depends_on:
      ray-head:
        condition: service_healthy

  sweep:  # one-shot: docker compose run --rm sweep [jobs.sweep overrides...]
    <<: *qlambda
    profiles: ["sweep"]  # not part of `up`: a sweep is something you ask for
    restart: "no"
    entrypoint: ["/app/deploy/submit.sh", "jobs.sweep"]
    command: ["experiment=table1"]
    environment:
      <<: *client-env
    depends_on:
      ray-head:
        condition: service_healthy
      mlflow:
        condition: service_healthy

  nightly:  # Debian cron in the foreground; one job: deploy/nightly-job.sh
    <<: *qlambda
    user: root  # cron must start as root; the job itself runs as the image's user
    entrypoint: ["/app/deploy/nightly-cron.sh"]
    command: []
    environment:
      <<: *client-env
      NIGHTLY_SCHEDULE: ${NIGHTLY_SCHEDULE:-30 2 * * *}
      NIGHTLY_OVERRIDES: ${NIGHTLY_OVERRIDES:-experiment=table1}
      TZ: ${TZ:-UTC}
    depends_on:
      ray-head:
        condition: service_healthy
      mlflow:
        condition: service_healthy

volumes:
  pgdata:
  mlartifacts:
  head-runs:
