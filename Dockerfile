# The qlambda image: the project with the dependency versions its tests passed with
# (constraints.txt), Ray, MLflow (with the PostgreSQL driver), and Debian's cron for the
# nightly service. Every service of docker-compose.yml but postgres runs it.
#
# The base is a build argument: python:3.11-slim by default, or any Debian bookworm image
# (a plain one has no Python: Debian's python3, 3.11, is installed then). Everything is
# installed in a virtual environment, /opt/venv, on either base.
#   docker build --build-arg BASE_IMAGE=my-bookworm:latest -t qlambda:0.1.0 .
# For a build without a package index, put wheels in deploy/wheelhouse/ (pip wheel -c
# constraints.txt . psycopg2-binary setuptools -w deploy/wheelhouse): pip then uses them
# alone (deploy/compose-e2e.sh does this).
ARG BASE_IMAGE=python:3.11-slim
FROM ${BASE_IMAGE} AS system

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/home/qlambda/.cache/numba \
    RAY_USAGE_STATS_ENABLED=0 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

# cron runs the nightly; tzdata lets TZ pick the time zone of its schedule. In a container
# pam_loginuid cannot write the login uid, and Debian's cron then refuses to start the job.
# A base without Python gets Debian's (python3 is 3.11 on bookworm).
RUN packages="cron tzdata" \
 && if ! command -v python3 >/dev/null; then packages="$packages python3 python3-venv"; fi \
 && apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $packages \
 && rm -rf /var/lib/apt/lists/* \
 && sed -i 's/^\(session\s\+required\s\+pam_loginuid.so\)/# \1/' /etc/pam.d/cron \
 && python3 -c "import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 'Python 3.11 needed, the base has ' + sys.version)" \
 && python3 -m venv /opt/venv \
 && useradd --create-home --uid 1000 qlambda \
 && mkdir -p /mlartifacts /home/qlambda/.cache/numba \
 && chown qlambda:qlambda /mlartifacts /home/qlambda/.cache /home/qlambda/.cache/numba
WORKDIR /app

# The dependencies, in a stage of their own: the final image takes the virtual environment
# alone (not the wheels), and a code change does not reinstall them. The PostgreSQL driver is
# for the mlflow service (its backend store); it is pinned too. setuptools builds qlambda.
FROM system AS dependencies
# Must equal the ray pin in constraints.txt; docker-compose.yml passes the same value.
ARG RAY_VERSION=2.61.0
COPY pyproject.toml constraints.txt ./
COPY deploy/wheelhouse/ /tmp/wheelhouse/
RUN if ls /tmp/wheelhouse/*.whl >/dev/null 2>&1; then \
        export PIP_NO_INDEX=1 PIP_FIND_LINKS=/tmp/wheelhouse; fi \
 && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
 && pip install -c constraints.txt -r /tmp/requirements.txt psycopg2-binary 'setuptools>=68' \
 && python -c "import ray, sys; sys.exit(0 if ray.__version__ == '${RAY_VERSION}' else 'ray ' + ray.__version__ + ' installed, RAY_VERSION is ${RAY_VERSION}')"

FROM system
COPY --from=dependencies /opt/venv /opt/venv
# What the services run, and nothing else (not deploy/wheelhouse/: its wheels would stay in
# a layer of the image; not the host-side tools such as deploy/compose-e2e.sh).
COPY pyproject.toml constraints.txt README.md ./
COPY conf/ conf/
COPY qlambda/ qlambda/
COPY jobs/ jobs/
COPY deploy/submit.sh deploy/nightly-cron.sh deploy/nightly-job.sh deploy/healthcheck.py \
     deploy/crontab deploy/
# Every dependency is installed already: this installs qlambda alone, with no index needed.
RUN pip install -c constraints.txt . --no-build-isolation \
 && rm -rf build \
 && chmod 0755 deploy/*.sh \
 && mkdir -p /app/qlambda-runs && chown qlambda:qlambda /app/qlambda-runs

USER qlambda
# Compile the numba kernels once, into the image's cache ($NUMBA_CACHE_DIR/qlambda), so no
# worker compiles at run time. The cache is keyed by the package's source, so /app/qlambda
# (what Ray jobs import, from /app) and the installed copy share it. Before GIT_COMMIT, so
# that a new commit of the same code keeps this layer.
RUN python -c "import qlambda; qlambda.warm_up()"

# The build context has no .git: the commit the image was built from, for the runs'
# provenance (declared this late so that a new commit does not reinstall the dependencies).
ARG GIT_COMMIT=unknown
ENV QLAMBDA_GIT_COMMIT=${GIT_COMMIT}

EXPOSE 5000 6379 8265
CMD ["python", "-m", "jobs.sweep"]
