"""A report's MLflow side: a sweep read for its report (``prepare``), and a built report
logged to the sweep's parent run (``log``).

The building side (jobs.report.table1, and a preset's own report module: tables, figures,
claims) takes what ``prepare`` read, plain records, and hands back files and plain data
(``table1.log_view``). So the sweep's standby process (jobs.report.standby) builds its
sweep's report without importing MLflow, from what the sweep's own process, which has it
imported already, read and then logs: MLflow, with pandas, is imported once a sweep, not
twice (2.6 CPU-s). ``python -m jobs.table1`` does all three in one process.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from jobs import vocab
from jobs.report import results
from jobs.report.results import RecordedSweep, Selection, quiet_mlflow
from jobs.run.grid import REPORTS

TABLE1 = "jobs.report.table1"


@dataclass
class Prepared:
    """A sweep read for its report: everything its build needs (plain data: it is pickled
    to the standby)."""

    sweep: RecordedSweep
    selection: Selection
    out_dir: Path
    kind: str = TABLE1  # the module that builds it (``report_module_name``)
    retimed: dict = field(default_factory=dict)  # run id -> its re-timing
    retime_notes: list[str] = field(default_factory=list)


def default_out_dir(tracking_uri: str, parent_run_id: str) -> Path:
    """Beside a local SQLite store, where the sweep puts its reports (<store dir>/reports/
    <parent run id>); for any other store, reports/<parent run id> in the cwd."""
    database = vocab.sqlite_path(tracking_uri)
    if database is not None:
        if database.parent.is_dir() and os.access(database.parent, os.W_OK):
            return database.parent / "reports" / parent_run_id
    return Path("reports") / parent_run_id


def report_module_name(config) -> str:
    """The module that builds a sweep's report, as its recorded config's ``report`` says:
    jobs.report.table1 for ``true`` (Table 1), or ``jobs.report.<name>`` for a preset's own
    (``report: beyond | scale``: its ``build`` and ``summary_text``, without the paper's
    claims). An old sweep without a config is Table 1's."""
    name = config.get("report") if isinstance(config, dict) else None
    if isinstance(name, str) and name != "table1" and name in REPORTS:
        return f"jobs.report.{name}"
    return TABLE1


def wants_retiming(config) -> bool:
    return isinstance(config, dict) and config.get("rerun_timings") is True


def download_json_or_yaml(client, run_id: str, path: str):
    """An artifact of the parent run, parsed (None if it is not there or not readable)."""
    folder = os.path.dirname(path)
    try:
        if path not in {f.path for f in client.list_artifacts(run_id, folder or None)}:
            return None
        with tempfile.TemporaryDirectory() as tmp, quiet_mlflow():
            local = client.download_artifacts(run_id, path, tmp)
            with open(local, encoding="utf-8") as f:
                return json.load(f) if path.endswith(".json") else yaml.safe_load(f)
    except Exception:  # noqa: BLE001 - absent or unreadable: as if not there
        return None


def prepare(tracking_uri: str, experiment_name: str | None, parent_run_id: str | None, *,
            out_dir: str | os.PathLike | None = None, accept_code_versions: bool = False,
            rerun_timings: bool | None = None) -> Prepared:
    """The sweep's runs read and selected, its re-timings applied (those logged earlier, and
    with ``rerun_timings`` new ones: see jobs.report.table1), where its files go and which
    module builds it. Raises UserError (one line) on bad input: no such store, experiment or
    run, or an empty sweep."""
    sweep, selection = results.load(tracking_uri, experiment_name, parent_run_id,
                                    accept_code_versions=accept_code_versions)
    client = results.client_for(tracking_uri)
    retimed = download_json_or_yaml(client, sweep.run_id,
                                    f"{vocab.A_REPORT_DIR}/{vocab.A_RETIMED}") or {}
    retimed = {k: v for k, v in retimed.items() if isinstance(v, dict) and "cpu_time_s" in v}
    selection = results.apply_retimings(selection, retimed, sweep)
    config = download_json_or_yaml(client, sweep.run_id, vocab.A_CONFIG)
    notes: list[str] = []
    if rerun_timings is None and selection.timed_elsewhere:
        rerun_timings = wants_retiming(config)
    if rerun_timings and selection.timed_elsewhere:
        if config is None:
            notes.append(f"rerun_timings: nothing re-timed: the sweep recorded no "
                         f"{vocab.A_CONFIG} to take its runs' settings from.")
        else:
            from jobs.report.table1 import retime  # it runs learners: the building side

            fresh, notes = retime(sweep, selection, config)
            retimed |= fresh
            selection = results.apply_retimings(selection, retimed, sweep)
    out = Path(out_dir) if out_dir is not None else default_out_dir(tracking_uri, sweep.run_id)
    return Prepared(sweep, selection, out, report_module_name(config), retimed, notes)


def log(view: Mapping[str, Any]) -> None:
    """A built report (``table1.log_view``) logged to its sweep's parent run: every file as
    an artifact under table1/, the table also as an MLflow table, the verdicts as a tag, and
    each claim as a tag (verdict, statistic, interval) and metrics (``claim_<n>_statistic``,
    ``_low``, ``_high``). Rebuilding a report replaces the earlier one instead of appending
    to it."""
    from mlflow import MlflowClient
    from mlflow.entities import Metric, RunTag

    client = MlflowClient(tracking_uri=view["tracking_uri"])
    run_id = view["run_id"]
    with quiet_mlflow():
        for path in view["files"]:  # only ours: --out may name a folder holding more
            client.log_artifact(run_id, path, vocab.A_REPORT_DIR)
        _log_table(client, run_id, view["table"])
    now = vocab.now_ms()
    client.log_batch(run_id, metrics=[Metric(k, v, now, 0) for k, v in view["metrics"]],
                     tags=[RunTag(k, v) for k, v in view["tags"]])


def _log_table(client, run_id: str, data: dict[str, list]) -> None:
    existing = {f.path for f in client.list_artifacts(run_id, vocab.A_REPORT_DIR)}
    if vocab.A_TABLE not in existing:
        client.log_table(run_id, data=data, artifact_file=vocab.A_TABLE)
        return
    import pandas as pd  # log_table would append to it: overwrite it, in its format

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / Path(vocab.A_TABLE).name
        pd.DataFrame(data).to_json(path, orient="split", index=False, date_format="iso")
        client.log_artifact(run_id, str(path), vocab.A_REPORT_DIR)
