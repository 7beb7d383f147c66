#!/bin/sh
# One nightly reproduction on the compose cluster: what cron runs, and what you run to
# trigger one by hand:  docker compose exec nightly /app/deploy/nightly-job.sh
# Extra arguments are jobs.nightly overrides, after NIGHTLY_OVERRIDES (the later one wins).
set -eu
# cron starts jobs with an empty environment: nightly-cron.sh saved the container's.
env_file="${QLAMBDA_ENV_FILE:-/etc/qlambda/nightly.env}"
if [ -r "$env_file" ]; then
    . "$env_file"
fi
SUBMISSION_ID="nightly-$(date -u +%Y%m%dT%H%M%SZ)-$$"
export SUBMISSION_ID
# NIGHTLY_OVERRIDES is a space-separated list of overrides: split it on purpose, but do not
# let the shell expand globs in it (nightly.claims_must_hold=[5,6] is not a file pattern).
set -f
# shellcheck disable=SC2086
exec "$(dirname "$0")/submit.sh" jobs.nightly ${NIGHTLY_OVERRIDES:-} "$@"
