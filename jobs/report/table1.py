"""Table 1, Figures 4A/4B and 2 and the paper's claims, from a sweep recorded in MLflow.

    python -m jobs.table1                          # the latest sweep of experiment "qlambda"
    python -m jobs.table1 --parent-run RUN_ID --out reports/mine --strict
    python -m jobs.table1 --tracking-uri http://127.0.0.1:5000 --experiment nightly

Reads only the store (``jobs.report.results``), writes Markdown, CSV and LaTeX tables, PNG figures,
the claims and one self-contained HTML report into ``--out`` (default: beside a local
store, ``qlambda-runs/reports/<parent run id>``, as the sweep does), and logs them all as
artifacts of the sweep's parent run under ``table1/`` (the table also through
``MlflowClient.log_table``, so the UI shows it; each claim's verdict, statistic and 95%
interval also as the parent's tags and metrics). The sweep calls ``report_for_sweep`` at
its end (jobs/sweep.py, as the sweep command's last step); ``python -m jobs.table1``
(jobs/table1.py) is the command line.

CPU times: only runs timed by the sweep's code version on its host count (``jobs.report.results``).
With ``rerun_timings`` (the sweep's config key ``rerun_timings=true``, or ``--rerun-timings``)
the report re-runs, here, every run in the table whose CPU time another code version or host
measured, checks that it learns the same (its final and total performance, bit for bit),
and uses the new CPU time; the re-timings are logged as ``table1/retimed.json`` and read
back by later reports of the sweep, so a run is re-timed once.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from jobs import vocab
from jobs.provenance import package_version
from jobs.report import claims as claims_mod
from jobs.report import figures, forked, formats, results, stats, tables
from jobs.report import page as pages


@dataclass
class Report:
    """What one report built: where its files are, what it found and whether it was logged.

    ``os.fspath(report)`` is the HTML report's path.
    """

    out_dir: Path
    html: Path
    files: dict[str, Path]
    sweep: object  # jobs.report.results.RecordedSweep
    selection: object  # jobs.report.results.Selection
    rows: list
    claims: list
    lines: list  # the table's lines (jobs.report.tables.table_lines of rows), built once
    logged: bool = False
    retimed: dict = field(default_factory=dict)  # run id -> its re-measured CPU time
    retime_notes: list = field(default_factory=list)  # what rerun_timings did or could not

    def __fspath__(self) -> str:
        return str(self.html)

    @property
    def failed_claims(self) -> list:
        return [c for c in self.claims if c.failed]

    @property
    def partial(self) -> bool:
        return self.selection.partial


# --- the words around the table ---------------------------------------------------------


def describe_sweep(sweep) -> str:
    return (f"Sweep {sweep.run_id} ({sweep.run_name}), preset {sweep.preset}, experiment "
            f"{sweep.experiment_name!r}, sweep id {sweep.sweep_id}, code version "
            f"{sweep.code_version}, results version {sweep.results_version}.")


def status_line(selection) -> str:
    """Whether the table covers the whole sweep: PARTIAL SWEEP and what is left out, or not."""
    n = len(selection.included)
    # grid points seen: in the table, left out, or without any run (a left-out run whose
    # point has another run in the table is no extra point); a sweep that said how many
    # points it has may have more
    seen = n + len(selection.gaps) + len(selection.missing)
    planned = max(seen, selection.expected or 0)
    superseded = len(selection.excluded) - len(selection.gaps)
    extra = (f" {superseded} further run{'s' if superseded > 1 else ''} of grid points "
             f"already in the table (earlier attempts, reruns) {'are' if superseded > 1 else 'is'}"
             " listed below." if superseded else "")
    if not selection.partial:
        return f"Complete sweep: all {planned} grid points FINISHED and are in the table.{extra}"
    parts = [f"{k} {why}" for why, k in sorted(selection.reasons().items())]
    if selection.missing:
        parts.append(f"{len(selection.missing)} without any run")
    if planned > seen:
        parts.append(f"{planned - seen} planned but never recorded")
    return (f"PARTIAL SWEEP: {n} of {planned} grid points are in the table; left out: "
            f"{'; '.join(parts)} (listed below the table).{extra}")


def versions_line(sweep, selection) -> str | None:
    """Say so when the table holds runs of code versions other than the sweep's own."""
    others = {v: n for v, n in selection.code_versions().items() if v != sweep.code_version}
    if not others:
        return None
    reused = len(selection.reused)
    versions = ", ".join(f"{v} ({n} runs)" for v, n in sorted(others.items(), key=str))
    return (f"Code versions: {sum(others.values())} of the {len(selection.included)} runs in "
            f"the table come from other code versions than the sweep's {sweep.code_version}: "
            f"{versions}; {reused} of them reused by the sweep from earlier sweeps. All have "
            f"the sweep's results version {sweep.results_version}.")


def timing_line(selection) -> str:
    """Which code version and host the CPU figures come from, and what they leave out."""
    code, host = selection.timing_reference
    out = (f"CPU times: runs timed by code version {code} on host {host or 'unknown'}; the CPU "
           "columns, CPU ratios and claims 1-4 use only these.")
    if selection.timed_elsewhere:
        reasons = sorted({e.reason.split(" (")[0].split(";")[0] for e in
                          selection.timed_elsewhere})
        out += (f" {len(selection.timed_elsewhere)} run(s) in the table were timed otherwise "
                f"({'; '.join(reasons)}) and are left out of them (listed below; "
                "rerun_timings=true re-times them).")
    return out


def notes_for(sweep, selection) -> list[str]:
    """The table's header: which sweep, complete or PARTIAL, any mix of code versions, and
    where the CPU times come from."""
    versions = versions_line(sweep, selection)
    return ([describe_sweep(sweep), status_line(selection)] + ([versions] if versions else [])
            + [timing_line(selection)])


def left_out_lines(selection) -> list[str]:
    lines = [f"- {e.point.describe} (run {e.point.run_id}): {e.reason}"
             + (" (its grid point is in the table through another run)" if e.superseded else "")
             for e in selection.excluded]
    lines += [f"- {m}: no run recorded" for m in selection.missing]
    return lines


def timing_lines(selection) -> list[str]:
    return [f"- {e.point.describe} (run {e.point.run_id}): CPU time {e.reason}"
            for e in selection.timed_elsewhere]


def _compact(values: Sequence[str]) -> str:
    """'0–19 (20)' for a run of integers, else the values."""
    try:
        numbers = sorted({int(float(v)) for v in values})
    except (TypeError, ValueError):
        return ", ".join(sorted({str(v) for v in values}))
    if len(numbers) > 3 and numbers == list(range(numbers[0], numbers[-1] + 1)):
        return f"{numbers[0]}–{numbers[-1]} ({len(numbers)})"
    return ", ".join(str(n) for n in numbers)


def grid_summary(selection, rows) -> list[tuple[str, str]]:
    points = list(selection.included) + [e.point for e in selection.excluded]
    grid = [("rows", "; ".join(r.system for r in rows))]
    for name in ("maze_index", "seed") + tuple(p for p in vocab.POINT_PARAMS
                                               if p not in ("maze_index", "seed")):
        values = [p.params[name] for p in points if name in p.params]
        if values:
            grid.append((name, _compact(values) if name in ("maze_index", "seed")
                         else ", ".join(sorted(set(values)))))
    return grid


def provenance(sweep) -> list[tuple[str, str]]:
    started = datetime.fromtimestamp(sweep.start_time / 1000, UTC).isoformat(timespec="seconds")
    return [
        ("tracking URI", sweep.tracking_uri),
        ("experiment", f"{sweep.experiment_name} (id {sweep.experiment_id})"),
        ("parent run", f"{sweep.run_id} ({sweep.run_name}), {sweep.status}, started {started}"),
        ("preset", sweep.preset), ("sweep id", sweep.sweep_id),
        ("code version", str(sweep.code_version)),
        ("results version", str(sweep.results_version)),
        ("git commit", str(sweep.git_commit)),
        ("report generated", datetime.now(UTC).isoformat(timespec="seconds")),
        ("report made by", "python -m jobs.table1 " + " ".join(sys.argv[1:])
         if sys.argv and sys.argv[0].endswith("table1.py") else "jobs.table1.report_for_sweep"),
        ("versions", ", ".join(f"{p} {package_version(p)}" for p in
                               ("qlambda", "mlflow", "numpy", "matplotlib"))
         + f", Python {platform.python_version()}"),
    ]


# --- building -------------------------------------------------------------------------


FORKED_FIGURES = ("fig4b", "perf_by_lambda")  # drawn in a forked child (jobs.report.forked)
# while this process draws the others and checks the claims: about half of the work each


def figure_calls(rows, points, counts=None) -> dict[str, Callable[[], bytes]]:
    """How to draw each of the report's PNGs, in the report's order; Figure 2 from
    ``counts``, or (none given) this code's own."""
    return {
        "fig4a": lambda: figures.figure_4a(rows, stats.curves_by_system(points, vocab.C_REWARD)),
        "fig4b": lambda: figures.figure_4b(rows, stats.curves_by_system(points, vocab.C_CPU)),
        "fig2": lambda: figures.figure_2(counts) if counts else figures.figure_2_of_this_code(),
        "cpu_by_lambda": lambda: figures.cpu_by_lambda(rows),
        "perf_by_lambda": lambda: figures.perf_by_lambda(rows),
    }


def claims_markdown(claims) -> str:
    out = ["# The paper's claims, checked", ""]
    for c in claims:
        out += [f"{c.number}. **{c.verdict}**: {c.statement}", f"   - test: {c.test}",
                f"   - statistic (the deciding comparison, 95% interval): {c.headline}",
                f"   - evidence: {c.evidence}", f"   - figures: {', '.join(c.figures)}", ""]
    return "\n".join(out)


def readme_markdown(sweep, notes, lines, verdicts) -> str:
    """Table 1 beside the paper's and the claims' verdicts, with the commands that made them:
    the section the README shows."""
    preset = "" if sweep.preset in ("table1", "?") else f" experiment={sweep.preset}"
    verdict_lines = [f"{c.number}. **{c.verdict}** {c.statement} {c.headline} (test: "
                     f"{c.test}. {c.evidence})" for c in verdicts]
    return "\n".join([
        "## Table 1, reproduced", "",
        f"Made by `python -m jobs.sweep{preset}` and `python -m jobs.table1 --parent-run "
        f"{sweep.run_id}`.", "",
        tables.markdown(lines, notes).rstrip(), "", "The paper's claims, checked:", "",
        *verdict_lines, ""])


def build(sweep, selection, out_dir: Path, *, counts=None, retimed=None,
          retime_notes=()) -> Report:
    """Write every file of the report into ``out_dir`` (created if absent)."""
    rows = stats.table_rows(selection.included)
    calls = figure_calls(rows, selection.included, counts)
    child = forked.Forked({name: calls[name] for name in FORKED_FIGURES})
    lines = tables.table_lines(rows)
    verdicts = claims_mod.check_claims(rows)
    notes = notes_for(sweep, selection) + list(retime_notes)
    drawn = {name: draw() for name, draw in calls.items() if name not in FORKED_FIGURES}
    drawn |= child.results()
    images = {name: drawn[name] for name in calls}
    left_out = left_out_lines(selection)
    timed_elsewhere = timing_lines(selection)
    texts = {
        "table1.md": "# Table 1\n\n" + tables.markdown(lines, notes)
        + ("\n## Left out of the table\n\n" + "\n".join(left_out) + "\n" if left_out else "")
        + ("\n## CPU times left out (timed by another code version or host)\n\n"
           + "\n".join(timed_elsewhere) + "\n" if timed_elsewhere else ""),
        "table1.csv": tables.to_csv(lines, notes),
        "table1.tex": tables.latex(lines, " ".join(notes)),
        "claims.md": claims_markdown(verdicts),
        "readme.md": readme_markdown(sweep, notes, lines, verdicts),
        "claims.json": json.dumps(formats.json_safe({
            "parent_run_id": sweep.run_id, "partial": selection.partial,
            "status": notes[1], "summary": formats.summary(verdicts),
            "confidence": stats.CONFIDENCE,
            "claims": [claims_mod.as_record(c) for c in verdicts],
            "table": tables.records(lines),
            "timing": {"code_version": selection.timing_reference[0],
                       "host": selection.timing_reference[1],
                       "left_out": timed_elsewhere, "retimed": sorted(retimed or {})},
            "left_out": left_out}), indent=2, ensure_ascii=False) + "\n",
    }
    if retimed:
        texts[vocab.A_RETIMED] = json.dumps(retimed, indent=2, sort_keys=True) + "\n"
    page = pages.ReportPage(
        title=f"Table 1 reproduction: {sweep.preset} sweep {sweep.run_id[:8]}",
        subtitle=notes[0], status=" ".join(notes[1:-1 - len(retime_notes)]),
        partial=selection.partial, lines=lines, claims=verdicts, figures=images,
        excluded=[(e.point.run_id, e.point.describe, e.point.status, e.reason)
                  for e in selection.excluded],
        missing=selection.missing, grid=grid_summary(selection, rows),
        provenance=provenance(sweep), parent_params=sweep.params, parent_tags=sweep.tags,
        timing=[(e.point.run_id, e.point.describe, e.reason) for e in selection.timed_elsewhere],
        timing_note=" ".join(notes[-1 - len(retime_notes):]), captions=figures.CAPTIONS)
    texts["report.html"] = pages.render(page)
    files = write_files(out_dir, texts, images)
    return Report(out_dir, files["report.html"], files, sweep, selection, rows, verdicts, lines,
                  retimed=dict(retimed or {}), retime_notes=list(retime_notes))


def write_files(out_dir: Path, texts: dict[str, str], images: dict[str, bytes]) -> dict[str, Path]:
    """A report's texts and PNGs (``<name>.png``) into ``out_dir`` (created if absent)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {}
    for name, text in texts.items():
        files[name] = out_dir / name
        files[name].write_text(text, encoding="utf-8")
    for name, png in images.items():
        files[f"{name}.png"] = out_dir / f"{name}.png"
        files[f"{name}.png"].write_bytes(png)
    return files


# --- what the parent run is given (jobs.report.results.log logs it) ---------------------


def _mlflow_table(lines) -> dict[str, list]:
    records = tables.records(lines)
    return {col: [None if r[col] == "" else r[col] for r in records]
            for col in tables.CSV_COLUMNS}


def log_view(report: Report) -> dict[str, Any]:
    """What logging ``report`` writes to its parent run, as plain data: its files, its table
    (as an MLflow table), the verdicts as a tag, and each claim as a tag and metrics."""
    claims = report.claims
    tags = [(vocab.TAG_CLAIMS, formats.summary(claims))] if claims else []
    tags += [(f"{vocab.TAG_CLAIM}{c.number}", f"{c.verdict} {c.headline}") for c in claims]
    metrics = [(f"claim_{c.number}_{name}", value) for c in claims
               for name, value in (("statistic", c.statistic), ("low", c.low),
                                   ("high", c.high)) if math.isfinite(value)]
    return {"tracking_uri": report.sweep.tracking_uri, "run_id": report.sweep.run_id,
            "files": [str(path) for path in report.files.values()],
            "table": _mlflow_table(report.lines), "tags": tags, "metrics": metrics}


# --- entry points -----------------------------------------------------------------------


def build_prepared(prepared: results.Prepared, counts=None):
    """The report of a sweep read by ``results.prepare``, its files written: (the Report, the
    module that built it)."""
    kind = importlib.import_module(prepared.kind)
    report = kind.build(prepared.sweep, prepared.selection, prepared.out_dir, counts=counts,
                        retimed=prepared.retimed, retime_notes=prepared.retime_notes)
    return report, kind


def built_for_the_sweep(prepared: results.Prepared) -> tuple[str, dict[str, Any]]:
    """The sweep's last step, the building side: the report built, and (what the terminal
    shows once it is logged, what logging it writes). The sweep's process logs it
    (``results.log``) and prints the text only then, a warning instead if logging fails."""
    report, kind = build_prepared(prepared)
    view = log_view(report)
    report.logged = True
    return kind.summary_text(report), view


def report_for_sweep(tracking_uri: str, experiment_name: str | None, parent_run_id: str | None,
                     *, out_dir: str | os.PathLike | None = None, log: bool = True,
                     accept_code_versions: bool = False, counts=None, echo=True,
                     rerun_timings: bool | None = None) -> Report:
    """Build the report of one sweep and log it to the sweep's parent run.

    ``parent_run_id`` None: the latest sweep of ``experiment_name``. ``echo``: print the
    table, the claims and where the files went to stdout (True), to a given stream, or not
    at all (False), so the end of a sweep shows the table. ``counts``: Figure 2's
    data (default: counted from the real learners, once per version of the code).
    ``rerun_timings``: re-time the runs another code version or host timed (see the module
    docstring); None: as the sweep's config says. Re-timings logged earlier are always
    used. Raises UserError (one-line message) on bad input: no such store, experiment or
    run, or an empty sweep.
    """
    prepared = results.prepare(tracking_uri, experiment_name, parent_run_id, out_dir=out_dir,
                               accept_code_versions=accept_code_versions,
                               rerun_timings=rerun_timings)
    report, kind = build_prepared(prepared, counts=counts)
    if log:
        results.log(log_view(report))
        report.logged = True
    if echo:
        print(kind.summary_text(report), file=sys.stdout if echo is True else echo, flush=True)
    return report


def summary_text(report: Report) -> str:
    """What the terminal shows: the table, the status, the claims and where things went."""
    out = notes_for(report.sweep, report.selection) + [
        "", tables.plain(report.lines), ""]
    out += [f"  claim {c.number}: {c.verdict:12}  {c.statement}  {c.headline}  [{c.evidence}]"
            for c in report.claims]
    out += ["", f"report: {report.html}"]
    if report.logged:
        out.append(f"logged to parent run {report.sweep.run_id} under artifacts "
                   f"{vocab.A_REPORT_DIR}/")
    return "\n".join(out)
