"""The nightly reproduction's judgement (``python -m jobs.nightly``, jobs/nightly.py, runs the
sweep and its report, then this module compares and records): one night of Table 1, checked.

    python -m jobs.nightly                                   # table1, local Ray, ./qlambda-runs
    python -m jobs.nightly experiment=smoke tracking.uri=http://127.0.0.1:5000 cluster.address=auto
    python -m jobs.nightly nightly.total_tolerance=0.05 nightly.claims_must_hold=[5,6,7]

Runs the preset (default ``table1``) as a fresh sweep (``rerun=true``: nothing is reused)
whose parent run is tagged ``qlambda.nightly=<date>``, builds Table 1 and its report
(``jobs.table1``), and compares them with

(a) the paper's claims: a claim of ``nightly.claims_must_hold`` (default: 1, 2, 3, 5, 6) that
    FAILs (one that is INCONCLUSIVE is reported, and is no regression), and
(b) the last successful nightly of the same preset in the same tracking store, run by run
    (paired by maze and seed, a maze's seeds averaged): a row whose total performance moved,
    relative to the baseline's mean, by significantly more than ``nightly.total_tolerance``
    (the 95% t interval of the per-maze changes lies wholly beyond ±tolerance), a claim that
    flipped from PASS to FAIL (of those that must hold), a CPU-time ratio (a row's CPU time
    over Q-learning's on the same maze and seed, which cancels the speed of the machine) that
    grew by significantly more than ``nightly.cpu_tolerance`` (unless the runs are too short
    to time: ``nightly.min_cpu_s``). A move beyond the tolerance that is not significant, or
    a row with fewer than 5 paired mazes, is noted, not a regression;

and, either way, runs missing from the table. Any of these is a regression: the Markdown
summary (always written) says which, is printed, logged to the nightly's parent run as
``nightly/summary.md``, and the exit status is 1. A nightly without regressions is tagged
``qlambda.nightly.status=ok`` and becomes the next night's baseline; a regressed one does
not, so a regression stays red until fixed. With no earlier good nightly it says so and
compares with the paper alone. Bad input, an unreachable tracking server or Ray cluster:
one line on stderr, exit 2, before anything runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime
from typing import Any

import numpy as np

from jobs import vocab
from jobs.errors import UserError
from jobs.provenance import code_version
from jobs.report import claims, results, stats
from jobs.report.stats import (
    CONFIDENCE,
    MIN_MAZES,
    TInterval,
    geometric_ratio,
    log_or_nan,
    paired_by_maze,
    t_interval,
)
from jobs.run import liteclient
from jobs.run.config import compose_config as compose_sweep_config
from jobs.run.config import resolve
from jobs.run.executor import probe_address
from jobs.run.grid import parse_sweep
from jobs.run.spool import driver_id
from jobs.run.sqlstore import Metric, Param, RunTag
from jobs.run.tracking import Tracker

NIGHTLY_GROUP = "+nightly=default"  # conf/nightly/default.yaml, composed over conf/sweep.yaml
CLAIM_NUMBERS = tuple(range(1, 8))
Q_LEARNING = "Q-learning"

# --- options ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Options:
    total_tolerance: float
    cpu_tolerance: float
    min_cpu_s: float
    claims_must_hold: tuple[int, ...]
    baseline: str | None
    date: str
    out_dir: str | None


def parse_options(raw: dict[str, Any]) -> Options:
    """The ``nightly`` section of the composed config, validated (UserError names the key)."""
    known = {f for f in Options.__dataclass_fields__}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise UserError(f"unknown config key nightly.{unknown[0]} (nightly has: "
                        f"{', '.join(sorted(known))})")
    return Options(
        total_tolerance=_tolerance(raw.get("total_tolerance"), "nightly.total_tolerance"),
        cpu_tolerance=_tolerance(raw.get("cpu_tolerance"), "nightly.cpu_tolerance"),
        min_cpu_s=_tolerance(raw.get("min_cpu_s"), "nightly.min_cpu_s"),
        claims_must_hold=_claims(raw.get("claims_must_hold")),
        baseline=_optional_str(raw.get("baseline"), "nightly.baseline"),
        date=_date(raw.get("date")),
        out_dir=_optional_str(raw.get("out_dir"), "nightly.out_dir"))


def _tolerance(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
        raise UserError(f"{key}={value!r}: must be a number >= 0")
    return float(value)


def _claims(value: Any) -> tuple[int, ...]:
    if value == "all":
        return CLAIM_NUMBERS
    if value in ("none", None):
        return ()
    if isinstance(value, list) and all(isinstance(v, int) and v in CLAIM_NUMBERS for v in value):
        return tuple(sorted(set(value)))
    raise UserError(f"nightly.claims_must_hold={value!r}: must be all, none or a list of "
                    "claim numbers 1-7")


def _optional_str(value: Any, key: str) -> str | None:
    if value is None or isinstance(value, str) and value:
        return value
    raise UserError(f"{key}={value!r}: must be a string or null")


def _date(value: Any) -> str:
    if value is None:
        return datetime.now().astimezone().date().isoformat()
    try:
        return datetime.strptime(str(value), "%Y-%m-%d").date().isoformat()
    except ValueError:
        raise UserError(f"nightly.date={value!r}: must be a date, YYYY-MM-DD") from None


def compose_config(overrides: Sequence[str]):
    """conf/sweep.yaml + conf/nightly/default.yaml + the overrides (Hydra's compose API)."""
    return compose_sweep_config([NIGHTLY_GROUP, *overrides])


def load(overrides: Sequence[str]):
    """(the validated jobs.run.grid.Sweep, the nightly Options) for these overrides."""
    config = resolve(compose_config(overrides))
    options = parse_options(config.pop("nightly", None) or {})
    return parse_sweep(config), options


# --- one night's Table 1, as the comparison sees it ---------------------------------------


@dataclass(frozen=True)
class Night:
    run_id: str
    date: str | None
    code_version: str | None
    sweep_id: str
    rows: list  # jobs.report.stats.Row
    claims: list  # jobs.report.formats.Claim
    selection: Any  # jobs.report.results.Selection; None if no run could go into the table
    failure: str | None = None  # why there is no table at all

    @property
    def rows_by_name(self) -> dict[str, Any]:
        return {row.system: row for row in self.rows}

    @property
    def claims_by_number(self) -> dict[int, Any]:
        return {claim.number: claim for claim in self.claims}


def night_from_store(tracking_uri: str, run_id: str) -> Night:
    """A recorded sweep's Table 1 and claims, rebuilt from the store alone (no curves), from
    the same runs jobs.table1 reads: its child runs and the earlier runs it reused."""

    client = results.client_for(tracking_uri)
    sweep = results.find_sweep(client, tracking_uri, None, run_id)
    selection = results.selection_of(client, sweep)
    rows = stats.table_rows(selection.included)
    return Night(sweep.run_id, sweep.tags.get(vocab.TAG_NIGHTLY), sweep.code_version,
                 sweep.sweep_id, rows, claims.check_claims(rows), selection)


def empty_night(run_id: str, date: str, sweep_id: str, why: str) -> Night:

    return Night(run_id, date, code_version(), sweep_id, [], [], None, failure=why)


def night_from_report(report, date: str) -> Night:
    sweep = report.sweep
    return Night(sweep.run_id, date, sweep.code_version, sweep.sweep_id, list(report.rows),
                 list(report.claims), report.selection)


# --- the comparisons (pure) -------------------------------------------------------------


@dataclass(frozen=True)
class Finding:
    kind: str  # "missing", "total", "cpu", "claim", "grid"
    regression: bool
    text: str


def _pct(fraction: float) -> str:
    return "∞%" if math.isinf(fraction) else f"{fraction:+.1%}"


def _relative(now: float, before: float) -> float:
    if before == 0:
        return 0.0 if now == 0 else math.inf
    return (now - before) / abs(before)


def missing_runs(night: Night) -> list[Finding]:
    """Grid points that are not in this night's table: failed, incomplete, never recorded."""
    if night.failure is not None:
        return [Finding("missing", True, f"no Table 1 at all: {night.failure}")]
    selection = night.selection
    lost = selection.gaps  # a left-out run of a grid point the table has anyway is not missing
    lines = [f"{e.point.describe}: {e.reason}" for e in lost]
    lines += [f"{m}: no run recorded" for m in selection.missing]
    never = 0
    if selection.expected is not None:
        never = selection.expected - len(selection.included) - len(lost) - len(selection.missing)
    if never > 0:
        lines.append(f"{never} planned run(s) never recorded")
    if not lines:
        return []
    shown = "; ".join(lines[:10]) + (f"; and {len(lines) - 10} more" if len(lines) > 10 else "")
    count = len(lost) + len(selection.missing) + max(never, 0)
    return [Finding("missing", True, f"{count} run(s) missing from Table 1: {shown}")]


def _q_row(rows: Sequence):
    return next((r for r in rows if r.base_system == Q_LEARNING), None)


def _q_cpu(rows: Sequence) -> float:
    q = _q_row(rows)
    return q.cpu.mean if q is not None else math.nan


def cpu_ratios(rows: Sequence) -> dict[str, float]:
    """Each row's CPU time over Q-learning's on the same maze and seed (the geometric mean
    over mazes): the machine's speed cancels out."""
    q = _q_row(rows)
    if q is None:
        return {}
    out = {}
    for r in rows:
        if r is q:
            continue
        ratio = geometric_ratio(r.paired(vocab.M_CPU), q.paired(vocab.M_CPU))
        if not math.isnan(ratio.value):
            out[r.system] = ratio.value
    return out


def total_change(row, old) -> TInterval:
    """The change of total performance from ``old`` to ``row``, run by run (paired by maze
    and seed, a maze's seeds averaged), as a fraction of old's mean, with its 95% t interval."""
    now, before = paired_by_maze(row.paired(vocab.M_TOTAL), old.paired(vocab.M_TOTAL))
    scale = abs(float(before.mean())) if before.size else math.nan
    if not scale > 0:
        return TInterval(math.nan, math.nan, math.nan, int(now.size))
    return t_interval((now - before) / scale)


def cpu_change(row, old, q_now, q_before) -> TInterval:
    """The change of row's CPU time over Q-learning's (the same maze and seed) from the
    previous night, as a log ratio per maze, with its 95% t interval."""
    keys = set(row.paired(vocab.M_CPU)) & set(q_now.paired(vocab.M_CPU)) & set(
        old.paired(vocab.M_CPU)) & set(q_before.paired(vocab.M_CPU))

    def log_ratio(a, b):
        a, b = a.paired(vocab.M_CPU), b.paired(vocab.M_CPU)
        return {k: log_or_nan(a[k]) - log_or_nan(b[k]) for k in keys}

    now, before = paired_by_maze(log_ratio(row, q_now), log_ratio(old, q_before))
    return t_interval(now - before)


def _interval_pct(change: TInterval, log: bool = False) -> str:
    def pct(x):
        return _pct(math.expm1(x) if log else x)

    return f"{pct(change.mean)} (95% interval {pct(change.low)} to {pct(change.high)}, " \
           f"{change.n} mazes)"


def compare_claims(night: Night, previous: Night | None, opts: Options) -> list[Finding]:
    """A claim of ``nightly.claims_must_hold`` that FAILs is a regression: against the paper,
    and, if it passed in the previous nightly, a flip. A claim that is INCONCLUSIVE (its
    interval straddles its bar, or too few mazes) is reported, never a regression; other
    claims' changes are notes (a smoke preset's tiny runs cannot bear out the CPU-time
    claims, say)."""
    before = previous.claims_by_number if previous else {}
    out = []
    for claim in night.claims:
        old = before.get(claim.number)
        must = claim.number in opts.claims_must_hold
        if claim.verdict == "FAIL":
            flipped = old is not None and old.verdict == "PASS"
            what = "flipped PASS → FAIL" if flipped else "FAILs against the paper"
            text = f"claim {claim.number} {what}: {claim.statement} [{claim.evidence}]"
            if old is not None and not flipped:
                text += f" (also {old.verdict} in nightly {previous.run_id})"
            if not must:
                text += "; not in nightly.claims_must_hold"
            out.append(Finding("claim", must, text))
        elif claim.verdict == "INCONCLUSIVE" and must:
            was = f" (was {old.verdict})" if old is not None else ""
            out.append(Finding("claim", False, (
                f"claim {claim.number} is INCONCLUSIVE{was}: {claim.statement} "
                f"{claim.headline}; not a regression [{claim.evidence}]")))
        elif old is not None and old.verdict != claim.verdict:
            out.append(Finding("claim", False, f"claim {claim.number} {old.verdict} → "
                                               f"{claim.verdict}: {claim.statement}"))
    return out


def compare_rows(night: Night, previous: Night, opts: Options) -> list[Finding]:
    """(b) row by row against the previous nightly, run by run: totals, CPU ratios, runs."""
    now, before = night.rows_by_name, previous.rows_by_name
    out = []
    q_now, q_before = _q_row(night.rows), _q_row(previous.rows)
    q_times = (_q_cpu(night.rows), _q_cpu(previous.rows))
    shortest = math.nan if any(math.isnan(t) for t in q_times) else min(q_times)
    compare_cpu = q_now is not None and q_before is not None and not shortest < opts.min_cpu_s
    if shortest < opts.min_cpu_s:  # milliseconds of CPU are timer noise, not a measurement
        out.append(Finding("cpu", False, (
            f"CPU-time ratios not compared: Q-learning's runs took {shortest * 1000:.3g} ms of "
            f"CPU, less than nightly.min_cpu_s={opts.min_cpu_s:g} s")))
    if night.sweep_id != previous.sweep_id:
        out.append(Finding("grid", False, f"the grid changed since nightly {previous.run_id} "
                                          f"(sweep id {previous.sweep_id} → {night.sweep_id})"))
    tol, cpu_tol = opts.total_tolerance, opts.cpu_tolerance
    for name, old in before.items():
        row = now.get(name)
        if row is None:
            out.append(Finding("missing", True, f"{name} is missing (nightly {previous.run_id} "
                                                f"had {old.n_runs} run(s))"))
            continue
        if row.n_runs < old.n_runs:
            out.append(Finding("missing", True, f"{name} has {row.n_runs} run(s), nightly "
                                                f"{previous.run_id} had {old.n_runs}"))
        if math.isnan(row.total.mean) and not math.isnan(old.total.mean):
            out.append(Finding("total", True, f"{name} has no total performance (nightly "
                                              f"{previous.run_id} had {old.total.mean:.6g})"))
        else:
            out += _judged("total", f"total performance of {name}", total_change(row, old),
                           tol, f"±{tol:.1%}", both_ways=True)
        if compare_cpu and name != Q_LEARNING:
            out += _judged("cpu", f"CPU time of {name} relative to Q-learning",
                           cpu_change(row, old, q_now, q_before), math.log1p(cpu_tol),
                           f"+{cpu_tol:.0%}", both_ways=False, log=True)
    for name in now.keys() - before.keys():
        out.append(Finding("grid", False, f"{name} is new (not in nightly {previous.run_id})"))
    if before and math.isnan(shortest):
        out.append(Finding("cpu", False, "no Q-learning row in both nightlies: CPU-time ratios "
                                         "not compared"))
    return out


def _judged(kind: str, what: str, change: TInterval, tolerance: float, shown: str, *,
            both_ways: bool, log: bool = False) -> list[Finding]:
    """A regression when the whole 95% interval of the paired change lies beyond the
    tolerance (above it; for ``both_ways`` also below minus it); a note when the change is
    beyond it but not significantly, or when there are too few mazes to judge it."""
    if change.n == 0 or math.isnan(change.mean):
        return []
    if change.n < MIN_MAZES:
        if change.mean == 0 or (np.isfinite(change.low) and change.low == change.high == 0):
            return []
        return [Finding(kind, False, f"{what} moved {_interval_pct(change, log)}: only "
                                     f"{change.n} paired maze(s), not judged (a test needs "
                                     f"{MIN_MAZES})")]
    beyond = change.low > tolerance or (both_ways and change.high < -tolerance)
    if beyond:
        return [Finding(kind, True, f"{what} moved {_interval_pct(change, log)}, significantly "
                                    f"beyond the tolerance {shown}")]
    if change.mean > tolerance or (both_ways and change.mean < -tolerance):
        return [Finding(kind, False, f"{what} moved {_interval_pct(change, log)}: beyond the "
                                     f"tolerance {shown} but not significantly, not a "
                                     "regression")]
    return []


def compare(night: Night, previous: Night | None, opts: Options) -> list[Finding]:
    findings = missing_runs(night) + compare_claims(night, previous, opts)
    if previous is not None:
        findings += compare_rows(night, previous, opts)
    return findings


# --- the summary ----------------------------------------------------------------------


def _fmt(value: float, digits: int = 4) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}g}"


def table_markdown(night: Night, previous: Night | None) -> list[str]:
    before = previous.rows_by_name if previous else {}
    ratios_now = cpu_ratios(night.rows)
    ratios_before = cpu_ratios(previous.rows) if previous else {}
    head = ["| row | runs | total now | total before | Δ total (paired, 95% interval) | "
            "CPU/Q now | CPU/Q before |", "|---|---:|---:|---:|---:|---:|---:|"]
    lines = []
    for row in night.rows:
        old = before.get(row.system)
        delta = "–"
        if old:
            change = total_change(row, old)
            delta = (_pct(_relative(row.total.mean, old.total.mean)) if math.isnan(change.low)
                     else f"{_pct(change.mean)} [{_pct(change.low)}, {_pct(change.high)}]")
        lines.append(
            f"| {row.system} | {row.n_runs} | {_fmt(row.total.mean)} | "
            f"{_fmt(old.total.mean) if old else '–'} | {delta} | "
            f"{_fmt(ratios_now.get(row.system, math.nan), 3)} | "
            f"{_fmt(ratios_before.get(row.system, math.nan), 3)} |")
    return head + lines


def claims_markdown(night: Night, previous: Night | None, opts: Options) -> list[str]:
    before = previous.claims_by_number if previous else {}
    out = ["| # | the paper's claim | now | statistic [95% interval] | before | must hold |",
           "|---|---|---|---:|---|---|"]
    for claim in night.claims:
        old = before.get(claim.number)
        must = "yes" if claim.number in opts.claims_must_hold else "no"
        out.append(f"| {claim.number} | {claim.statement} | {claim.verdict} | "
                   f"{claim.headline} | {old.verdict if old else '–'} | {must} |")
    return out


def summary_markdown(night: Night, previous: Night | None, findings: Sequence[Finding],
                     opts: Options, *, preset: str, experiment: str, tracking_uri: str,
                     baseline_note: str) -> str:
    regressions = [f for f in findings if f.regression]
    notes = [f for f in findings if not f.regression]
    verdict = f"REGRESSION ({len(regressions)})" if regressions else "OK"
    out = [f"# Nightly {night.date}: {verdict}", "",
           f"Preset **{preset}**, parent run `{night.run_id}` in experiment `{experiment}` "
           f"at {tracking_uri}; code version {night.code_version}, sweep id {night.sweep_id}.",
           "", f"Compared with: the paper's claims (must hold: "
           f"{', '.join(map(str, opts.claims_must_hold)) or 'none'}), and {baseline_note}.", ""]
    out += ["## Regressions", ""] + ([f"- {f.text}" for f in regressions] or ["- none"]) + [""]
    if notes:
        out += ["## Notes", ""] + [f"- {f.text}" for f in notes] + [""]
    out += ["## Table 1, now and before", ""] + table_markdown(night, previous) + [""]
    out += ["## Claims", ""] + claims_markdown(night, previous, opts) + [""]
    out += [f"Tolerances: total performance ±{opts.total_tolerance:.1%}, CPU time / "
            f"Q-learning +{opts.cpu_tolerance:.0%}; a regression is a change whose "
            f"{CONFIDENCE:.0%} interval (runs paired by maze and seed) lies wholly beyond "
            "its tolerance.", ""]
    return "\n".join(out)


# --- the store: previous nightlies, the nightly's own parent run ----------------------------


def previous_nightly(tracker, preset: str, baseline: str | None) -> str | None:
    """The parent run to compare with: ``baseline``, else the newest good nightly of
    ``preset`` in the tracker's experiment (None: there is none)."""
    if baseline is not None:
        runs = tracker.search(f"attributes.run_id = '{baseline}'")
        if not runs or runs[0].data.tags.get(vocab.TAG_ROLE) != vocab.ROLE_SWEEP:
            raise UserError(f"nightly.baseline={baseline}: no sweep parent run with that id in "
                            f"experiment {tracker.experiment_name!r} at {tracker.uri}")
        return baseline
    runs = tracker.search(
        f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}' and "
        f"tags.`{vocab.TAG_PRESET}` = '{preset}' and "
        f"tags.`{vocab.TAG_NIGHTLY_STATUS}` = '{vocab.NIGHTLY_OK}'")
    if not runs:
        return None
    return max(runs, key=lambda r: r.info.start_time or 0).info.run_id


def find_own_parent(tracker, sweep_id: str) -> str | None:
    """The parent run this process's sweep just created (jobs.sweep.run_sweep returns only
    an exit code): the newest sweep of ``sweep_id`` whose driver is this process."""

    driver = driver_id()
    runs = tracker.search(f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}' and "
                          f"tags.`{vocab.TAG_SWEEP_ID}` = '{sweep_id}' and "
                          f"tags.`{vocab.TAG_DRIVER}` = '{driver}'")
    return max(runs, key=lambda r: r.info.start_time or 0).info.run_id if runs else None


def record(tracker, run_id: str, summary: str, findings: Sequence[Finding], opts: Options,
           baseline: str | None) -> None:
    """The verdict on the nightly's parent run: the summary, the findings, the options, and
    last the status tag, so a nightly that broke while recording is never a baseline."""
    client = tracker.client
    status = vocab.NIGHTLY_REGRESSION if any(f.regression for f in findings) else vocab.NIGHTLY_OK
    client.log_text(run_id, summary, vocab.A_NIGHTLY_SUMMARY)
    client.log_dict(run_id, {"status": status, "baseline": baseline, "options": asdict(opts),
                             "findings": [asdict(f) for f in findings]}, vocab.A_NIGHTLY_COMPARISON)
    params = [Param(f"nightly.{key}", str(getattr(opts, key)))  # str(): as log_param writes
              for key in ("total_tolerance", "cpu_tolerance")]
    params.append(Param("nightly.claims_must_hold", str(list(opts.claims_must_hold))))
    metrics = [Metric("nightly_regressions", float(sum(f.regression for f in findings)),
                      vocab.now_ms(), 0)]
    tags = [RunTag(vocab.TAG_NIGHTLY, opts.date),
            RunTag(vocab.TAG_NIGHTLY_BASELINE, baseline or "paper")]
    client.log_batch(run_id, *liteclient.entities(client, metrics, params, tags))
    client.set_tag(run_id, vocab.TAG_NIGHTLY_STATUS, status)  # last: a verdict is whole


# --- the night ------------------------------------------------------------------------------


@dataclass
class NightReport:
    run_id: str
    findings: list[Finding] = field(default_factory=list)
    summary: str = ""

    @property
    def regressed(self) -> bool:
        return any(f.regression for f in self.findings)


def preflight(sweep) -> None:
    """Fail in one line, before anything starts, if the server or the cluster is not there."""

    Tracker(sweep.tracking).probe()
    if not sweep.cluster.is_local:
        probe_address(sweep.cluster.address, min(sweep.cluster.connect_timeout_s, 5.0))


def baseline_note(previous: Night | None) -> str:
    if previous is None:
        return "no previous successful nightly of this preset in this store (the paper alone)"
    return (f"nightly `{previous.run_id}` of {previous.date or '?'} (code version "
            f"{previous.code_version})")
