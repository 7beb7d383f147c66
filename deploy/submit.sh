#!/bin/sh
# Run `python -m MODULE [OVERRIDES...]` as a Ray job on the compose cluster:
#   deploy/submit.sh jobs.sweep experiment=smoke
# The driver runs on ray-head (next to the GCS; its logs stay in the Ray dashboard), this
# container streams them and exits with the job's status (0 succeeded, 1 failed).
# Needs RAY_API_SERVER_ADDRESS, RAY_AUTH_TOKEN and MLFLOW_TRACKING_URI (docker-compose.yml
# sets them). SUBMISSION_ID, if set, names the job (ray job logs SUBMISSION_ID).
set -eu
if [ $# -lt 1 ]; then
    echo "usage: $0 MODULE [OVERRIDES...]" >&2
    exit 2
fi
module="$1"
shift
set -- --address "${RAY_API_SERVER_ADDRESS:?}" ${SUBMISSION_ID:+--submission-id "$SUBMISSION_ID"} \
    -- python -m "$module" cluster.address=auto "tracking.uri=${MLFLOW_TRACKING_URI:?}" "$@"
exec ray job submit "$@"
