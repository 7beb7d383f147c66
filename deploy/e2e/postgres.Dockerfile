# PostgreSQL 15 from Debian's packages, for deploy/compose-e2e.sh on a Docker host that can
# pull no image: the same contract as the official postgres:15-bookworm for what
# docker-compose.yml uses (POSTGRES_USER, POSTGRES_DB, POSTGRES_PASSWORD on first start,
# data in /var/lib/postgresql/data, pg_isready for the healthcheck, port 5432).
ARG BASE_IMAGE=debian:bookworm-slim
FROM ${BASE_IMAGE}
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends postgresql-15 \
 && rm -rf /var/lib/apt/lists/*
COPY postgres-entrypoint.sh /usr/local/bin/postgres-entrypoint.sh
ENV PGDATA=/var/lib/postgresql/data PATH=/usr/lib/postgresql/15/bin:$PATH
STOPSIGNAL SIGINT
EXPOSE 5432
ENTRYPOINT ["/usr/local/bin/postgres-entrypoint.sh"]
