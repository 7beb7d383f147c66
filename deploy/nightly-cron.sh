#!/bin/sh
# The nightly service: Debian's cron in the foreground with one job, deploy/nightly-job.sh,
# at NIGHTLY_SCHEDULE (five cron fields, local time of TZ; default 02:30 every day).
#   nightly-cron.sh           write the cron entry and the job's environment, run cron
#   nightly-cron.sh --print   print the cron entry and exit (tests, or to check a schedule)
set -eu
mode="${1:-run}"
schedule="${NIGHTLY_SCHEDULE:-30 2 * * *}"
app="${QLAMBDA_APP_DIR:-/app}"
job_user="${QLAMBDA_JOB_USER:-qlambda}"

# cron ignores a bad line silently (it would tell syslog, which a container lacks): refuse
# anything but five fields of cron characters, here, at start.
# shellcheck disable=SC2086
set -f && set -- $schedule && set +f
if [ $# -ne 5 ] || printf '%s' "$schedule" | grep -q '[^0-9A-Za-z*,/ -]'; then
    echo "NIGHTLY_SCHEDULE must be five cron fields (minute hour day month weekday), got: '$schedule'" >&2
    exit 2
fi

# The job starts as root so that its output can reach the container's log (/proc/1/fd/*),
# then setpriv drops to the image's user (and that user's HOME) before anything of ours runs.
entry="$schedule root setpriv --reuid=$job_user --regid=$job_user --init-groups --reset-env $app/deploy/nightly-job.sh >/proc/1/fd/1 2>/proc/1/fd/2"
if [ "$mode" = "--print" ]; then
    printf '%s\n' "$entry"
    exit 0
fi

env_file="${QLAMBDA_ENV_FILE:-/etc/qlambda/nightly.env}"
cron_dir="${QLAMBDA_CRON_DIR:-/etc/cron.d}"
mkdir -p "$(dirname "$env_file")" "$cron_dir"
umask 077
# The settings the job needs, quoted for sh by `export -p`; the file holds RAY_AUTH_TOKEN,
# so only the job's user may read it.
export -p | grep -E '^export (RAY_|MLFLOW_|NIGHTLY_|QLAMBDA_|TZ=|PATH=|NUMBA_|PYTHON)' > "$env_file"
chown "$job_user" "$env_file"
printf '# written by deploy/nightly-cron.sh at container start\nSHELL=/bin/sh\n%s\n' "$entry" \
    > "$cron_dir/qlambda-nightly"
chmod 0644 "$cron_dir/qlambda-nightly"
echo "nightly: '$schedule' (TZ=${TZ:-UTC}) runs $app/deploy/nightly-job.sh ${NIGHTLY_OVERRIDES:-}"
exec cron -f
