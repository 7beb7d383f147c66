"""The schedule and the scripts of the deployment, run for real where Docker is not needed.

deploy/crontab is the laptop's crontab line; deploy/nightly-cron.sh writes the compose
nightly's cron entry from NIGHTLY_SCHEDULE and starts cron; deploy/nightly-job.sh and
deploy/submit.sh turn a nightly into a `ray job submit`. A `ray` and a `cron` that only
record their arguments stand in for the two daemons.
"""

from __future__ import annotations

import getpass
import os
import stat
import subprocess
import sys
from datetime import datetime, timedelta

import pytest
from croniter import croniter
from deploy_support import REPO, job_entrypoint, options, run_with_recording_ray

DEPLOY = REPO / "deploy"
CLIENT_ENV = {  # what docker-compose.yml gives the nightly service
    "RAY_API_SERVER_ADDRESS": "http://ray-head:8265",
    "MLFLOW_TRACKING_URI": "http://mlflow:5000",
    "RAY_AUTH_MODE": "token",
    "RAY_AUTH_TOKEN": "t" * 64,
}


def cron_lines(text: str) -> list[str]:
    """Entries of a crontab: not comments, not blank, not NAME=value settings."""
    return [line for line in text.splitlines()
            if line.strip() and not line.lstrip().startswith("#")
            and "=" not in line.split()[0]]


def assert_daily(schedule: str) -> None:
    assert croniter.is_valid(schedule), f"not a cron schedule: {schedule!r}"
    runs = croniter(schedule, datetime(2026, 1, 1))
    first, second = runs.get_next(datetime), runs.get_next(datetime)
    assert second - first == timedelta(days=1), f"{schedule!r} is not once a night"


# --- the laptop's crontab line ----------------------------------------------------------


def test_the_laptop_crontab_runs_jobs_nightly_once_a_night():
    entries = cron_lines((DEPLOY / "crontab").read_text())
    assert len(entries) == 1, f"deploy/crontab should hold one entry, has {entries}"
    fields = entries[0].split(None, 5)
    assert_daily(" ".join(fields[:5]))
    command = fields[5]
    assert "python -m jobs.nightly" in command
    assert "%" not in command, "cron turns % into a newline: the command would be cut"


# --- the compose nightly's cron entry ---------------------------------------------------


def run_cron_script(env: dict[str, str], *args: str, tmp_path=None):
    full_env = {"PATH": os.environ["PATH"], **env}
    if tmp_path is not None:
        full_env["PATH"] = f"{recording_cron(tmp_path)}:{full_env['PATH']}"
    return subprocess.run(["sh", str(DEPLOY / "nightly-cron.sh"), *args], env=full_env,
                          capture_output=True, text=True, timeout=30)


def recording_cron(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    cron = bin_dir / "cron"
    cron.write_text("#!/bin/sh\necho \"CRON-ARGV $*\"\n")
    cron.chmod(0o755)
    return bin_dir


def system_cron_entry(line: str) -> tuple[str, str, str]:
    """(schedule, user, command) of an /etc/cron.d line (which has a user field)."""
    fields = line.split(None, 6)
    assert len(fields) == 7, f"not schedule + user + command: {line!r}"
    return " ".join(fields[:5]), fields[5], fields[6]


@pytest.mark.parametrize("schedule", [None, "0 4 * * *", "15 1 * * *"])
def test_the_nightly_service_schedules_the_job_at_the_configured_time(schedule):
    env = {} if schedule is None else {"NIGHTLY_SCHEDULE": schedule}
    result = run_cron_script(env, "--print")
    assert result.returncode == 0, result.stderr
    when, user, command = system_cron_entry(result.stdout.strip())
    assert when == (schedule or "30 2 * * *")
    assert_daily(when)
    assert user == "root", "the job must start as root to reach the container's log"
    assert "/app/deploy/nightly-job.sh" in command and (DEPLOY / "nightly-job.sh").is_file()
    assert "--reuid=qlambda" in command, "the job does not drop root"
    assert "%" not in command


def test_a_weekday_schedule_is_accepted():
    result = run_cron_script({"NIGHTLY_SCHEDULE": "0 4 * * 1-5"}, "--print")
    when, _, _ = system_cron_entry(result.stdout.strip())
    assert croniter.is_valid(when) and when == "0 4 * * 1-5"


@pytest.mark.parametrize("schedule", ["every night", "30 2 * *", "30 2 * * * *", "0 4 * * 1%2"])
def test_a_malformed_schedule_stops_the_service_with_a_message(schedule):
    result = run_cron_script({"NIGHTLY_SCHEDULE": schedule}, "--print")
    assert result.returncode == 2, f"{schedule!r} was accepted: {result.stdout}"
    assert "NIGHTLY_SCHEDULE" in result.stderr and schedule in result.stderr


def test_the_service_hands_its_settings_to_the_job_and_starts_cron(tmp_path):
    """cron gives a job an empty environment: the entrypoint saves the settings the job
    needs in a file only the job's user can read, writes the cron entry and execs cron."""
    env_file, cron_dir = tmp_path / "etc" / "nightly.env", tmp_path / "cron.d"
    env = {**CLIENT_ENV, "NIGHTLY_OVERRIDES": "experiment=smoke", "TZ": "Europe/Zurich",
           "UNRELATED_SECRET": "must-not-leak", "QLAMBDA_ENV_FILE": str(env_file),
           "QLAMBDA_CRON_DIR": str(cron_dir), "QLAMBDA_JOB_USER": getpass.getuser()}
    result = run_cron_script(env, tmp_path=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "CRON-ARGV -f" in result.stdout, "cron was not started in the foreground"
    saved = env_file.read_text()
    for name in ("RAY_API_SERVER_ADDRESS", "MLFLOW_TRACKING_URI", "RAY_AUTH_TOKEN",
                 "NIGHTLY_OVERRIDES", "TZ"):
        assert f"export {name}=" in saved, f"the job would not get {name}"
    assert "UNRELATED_SECRET" not in saved
    assert stat.S_IMODE(env_file.stat().st_mode) == 0o600, "the token file is readable by others"
    entry = (cron_dir / "qlambda-nightly").read_text()
    assert system_cron_entry(cron_lines(entry)[0])[0] == "30 2 * * *"
    mode = stat.S_IMODE((cron_dir / "qlambda-nightly").stat().st_mode)
    assert not mode & 0o022, "cron ignores cron.d files that group or others can write"


# --- from the job to `ray job submit` ---------------------------------------------------


def test_the_nightly_job_submits_jobs_nightly_to_the_cluster_with_its_saved_settings(tmp_path):
    env_file = tmp_path / "nightly.env"
    env_file.write_text("".join(f"export {k}='{v}'\n" for k, v in {
        **CLIENT_ENV, "NIGHTLY_OVERRIDES": "experiment=smoke nightly.total_tolerance=0.1"}.items()))
    ray_args, result = run_with_recording_ray(
        DEPLOY / "nightly-job.sh", ["nightly.cpu_tolerance=0.5"],
        {"QLAMBDA_ENV_FILE": str(env_file)}, tmp_path)
    assert result.returncode == 0, result.stderr
    flags = options(ray_args[2:])
    assert flags["address"] == "http://ray-head:8265"
    assert flags["submission-id"].startswith("nightly-"), "nightly jobs are not named"
    assert job_entrypoint(ray_args) == [
        "python", "-m", "jobs.nightly", "cluster.address=auto",
        "tracking.uri=http://mlflow:5000", "experiment=smoke", "nightly.total_tolerance=0.1",
        "nightly.cpu_tolerance=0.5"]


def test_submit_refuses_to_run_without_the_cluster_address(tmp_path):
    ray_args, result = run_with_recording_ray(
        DEPLOY / "submit.sh", ["jobs.sweep"], {"MLFLOW_TRACKING_URI": "http://mlflow:5000"},
        tmp_path)
    assert result.returncode != 0 and not ray_args
    assert "RAY_API_SERVER_ADDRESS" in result.stderr


def test_the_healthcheck_script_fails_on_an_unreachable_url():
    result = subprocess.run([sys.executable, str(DEPLOY / "healthcheck.py"),
                             "http://127.0.0.1:9/health"], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 1 and "127.0.0.1:9" in result.stderr
