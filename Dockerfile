# The qlambda image: the project with the dependency versions its tests passed with
# (constraints.txt), Ray, MLflow (with the PostgreSQL driver), and Debian's cron for the
# nightly service. Every service of docker-compose.yml but postgres runs it.
FROM python:3.11-slim

# Must equal the ray pin in constraints.txt; docker-compose.yml passes the same value.
ARG RAY_VERSION=2.61.0

ENV PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/home/qlambda/.cache/numba \
    RAY_USAGE_STATS_ENABLED=0

# cron runs the nightly; tzdata lets TZ pick the time zone of its schedule. In a container
# pam_loginuid cannot write the login uid, and Debian's cron then refuses to start the job.
RUN apt-get update \
 && apt-get install -y --no-install-recommends cron tzdata \
 && rm -rf /var/lib/apt/lists/* \
 && sed -i 's/^\(session\s\+required\s\+pam_loginuid.so\)/# \1/' /etc/pam.d/cron \
 && useradd --create-home --uid 1000 qlambda \
 && mkdir -p /mlartifacts /home/qlambda/.cache/numba \
 && chown qlambda:qlambda /mlartifacts /home/qlambda/.cache/numba

WORKDIR /app

# Dependencies first, in their own layer, so a code change does not reinstall them. The
# PostgreSQL driver is for the mlflow service (its backend store); it is pinned too.
COPY pyproject.toml constraints.txt ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
 && pip install -c constraints.txt -r /tmp/requirements.txt psycopg2-binary \
 && python -c "import ray, sys; sys.exit(0 if ray.__version__ == '${RAY_VERSION}' else 'ray ' + ray.__version__ + ' installed, RAY_VERSION is ${RAY_VERSION}')"

COPY . .
RUN pip install -c constraints.txt . \
 && chmod 0755 deploy/*.sh \
 && mkdir -p /app/qlambda-runs && chown qlambda:qlambda /app/qlambda-runs

# The build context has no .git: the commit the image was built from, for the runs'
# provenance (declared this late so that a new commit does not reinstall the dependencies).
ARG GIT_COMMIT=unknown
ENV QLAMBDA_GIT_COMMIT=${GIT_COMMIT}

USER qlambda
# Compile the numba kernels once, into the image, so no actor pays for it at start.
RUN python -c "import qlambda; qlambda.warm_up()"

EXPOSE 5000 6379 8265
CMD ["python", "-m", "jobs.sweep"]
