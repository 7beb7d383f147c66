"""jobs.nightly without servers: its options, its comparisons, and its fast failures.

The comparisons are pure functions of two nights' Table 1 rows (with their runs, by maze and
seed) and claims, so each rule of the issue is checked on hand-made rows: a total that moved
significantly beyond the tolerance (and one that moved as much, but not significantly), a
claim that flipped or turned INCONCLUSIVE, a CPU ratio that grew, runs that went missing,
too few mazes to judge, and no previous nightly at all.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jobs import vocab
from jobs.errors import UserError
from jobs.ops import nightly
from jobs.ops.nightly import Finding, Night, Options, compare
from jobs.report.formats import Claim
from jobs.report.results import Excluded, Selection
from jobs.report.stats import Row, Stat

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

OPTS = Options(total_tolerance=0.02, cpu_tolerance=0.25, min_cpu_s=0.05,
               claims_must_hold=(5, 6, 7),
               baseline=None, date="2026-01-02", out_dir=None)
PATTERN = np.random.default_rng(7).standard_normal(20)  # each maze's own level


def row(system: str, total: float, cpu: float, n: int = 20, algorithm: str = "fast",
        lam: float = 0.9, totals=None, cpus=None) -> Row:
    """A row of n runs (one a maze, seed 0): totals and CPU times spread 5% over the mazes
    by one pattern (the same mazes are hard for every row and night), or as given."""
    totals = total * (1 + 0.05 * PATTERN[:n]) if totals is None else np.asarray(totals)
    cpus = cpu * (1 + 0.05 * PATTERN[:n]) if cpus is None else np.asarray(cpus)
    samples = {vocab.M_TOTAL: tuple((i, 0, float(v)) for i, v in enumerate(totals)),
               vocab.M_CPU: tuple((i, 0, float(v)) for i, v in enumerate(cpus))}
    stat = lambda mean: Stat(mean, 0.1 * abs(mean), n)  # noqa: E731
    return Row(system=system, base_system=system, algorithm=algorithm, lam=lam, beta=0.2,
               n_runs=n, n_mazes=n, n_seeds=1, final=stat(40_000.0),
               total=Stat.of(totals), cpu=Stat.of(cpus), optimum=stat(41_500.0),
               updates_per_step=stat(13.0), samples=samples)


def scaled(r: Row, total: float = 1.0, cpu: float = 1.0, noise: float = 0.0) -> Row:
    """``r`` with every run's total times ``total`` (plus per-maze noise of that fraction)
    and CPU time times ``cpu``."""
    totals = np.array([v for _, _, v in r.samples[vocab.M_TOTAL]])
    cpus = np.array([v for _, _, v in r.samples[vocab.M_CPU]])
    jitter = noise * np.random.default_rng(3).standard_normal(totals.size)
    return row(r.system, 0.0, 0.0, n=r.n_runs, algorithm=r.algorithm, lam=r.lam,
               totals=totals * (total + jitter), cpus=cpus * cpu)


def claim(number: int, verdict: str) -> Claim:
    return Claim(number, f"claim {number} of the paper", "a test", verdict, "numbers")


FULL = Selection(included=[object()] * 60, excluded=[], missing=[], expected=60)


class Point:
    describe = "PW Q(0.9), maze 3, seed 0"


FAILED = Excluded(Point(), "FAILED: the run did not finish")


def night(run_id="now", rows=None, claims=None, selection=None, sweep_id="grid") -> Night:
    rows = rows if rows is not None else [
        row("Q-learning", 4.9e6, 1.0, algorithm="q", lam=0.0),
        row("Fast Q(0.9)", 9.2e6, 1.3), row("PW Q(0.9)", 9.4e6, 5.0, algorithm="pw")]
    claims = claims if claims is not None else [claim(n, "PASS") for n in range(1, 8)]
    return Night(run_id, "2026-01-02", "0.1.0+gabc", sweep_id, rows, claims,
                 selection or FULL)


def regressions(findings: list[Finding]) -> list[Finding]:
    return [f for f in findings if f.regression]


# --- comparisons ------------------------------------------------------------------------


def test_an_identical_night_has_no_regression():
    assert regressions(compare(night(), night("before"), OPTS)) == []


def test_no_previous_nightly_compares_with_the_paper_alone():
    findings = compare(night(claims=[claim(n, "PASS") for n in range(1, 7)] + [claim(7, "FAIL")]),
                       None, OPTS)
    assert [f.kind for f in regressions(findings)] == ["claim"]
    assert "claim 7 FAILs against the paper" in findings[0].text


def test_a_failing_claim_outside_claims_must_hold_is_only_a_note():
    claims = [claim(n, "FAIL" if n == 1 else "PASS") for n in range(1, 8)]
    findings = compare(night(claims=claims), night("before", claims=claims), OPTS)
    assert regressions(findings) == []
    assert any("claim 1" in f.text and "not in nightly.claims_must_hold" in f.text
               for f in findings)


def test_a_required_claim_that_flipped_from_pass_to_fail_is_a_regression():
    before = night("before")
    now = night(claims=[claim(n, "FAIL" if n == 6 else "PASS") for n in range(1, 8)])
    found = regressions(compare(now, before, OPTS))
    assert len(found) == 1 and "claim 6 flipped PASS → FAIL" in found[0].text


def test_a_flip_of_a_claim_that_need_not_hold_is_a_note():
    before = night("before")
    now = night(claims=[claim(n, "FAIL" if n == 2 else "PASS") for n in range(1, 8)])
    findings = compare(now, before, OPTS)
    assert regressions(findings) == []
    assert any("claim 2 flipped PASS → FAIL" in f.text for f in findings)


def test_by_default_every_claim_must_hold():
    now = night(claims=[claim(n, "FAIL" if n == 2 else "PASS") for n in range(1, 8)])
    all_claims = replace(OPTS, claims_must_hold=tuple(range(1, 8)))
    assert len(regressions(compare(now, night("before"), all_claims))) == 1


def test_a_required_claim_that_turned_inconclusive_is_reported_not_a_regression():
    now = night(claims=[claim(n, "INCONCLUSIVE" if n == 6 else "PASS") for n in range(1, 8)])
    findings = compare(now, night("before"), OPTS)
    assert regressions(findings) == []
    assert any("claim 6 is INCONCLUSIVE (was PASS)" in f.text and "not a regression" in f.text
               for f in findings), findings


def test_a_claim_that_recovered_is_a_note():
    before = night("before", claims=[claim(n, "FAIL" if n == 3 else "PASS") for n in range(1, 8)])
    findings = compare(night(), before, OPTS)
    assert regressions(findings) == [] and any("claim 3 FAIL → PASS" in f.text for f in findings)


@pytest.mark.parametrize("factor", [1.03, 0.97])
def test_a_total_that_moved_beyond_the_tolerance_either_way_is_a_regression(factor):
    now = night()
    now.rows[1] = scaled(now.rows[1], total=factor)
    found = regressions(compare(now, night("before"), OPTS))
    assert len(found) == 1 and found[0].kind == "total" and "Fast Q(0.9)" in found[0].text
    assert "significantly beyond the tolerance ±2.0%" in found[0].text, found[0].text


def test_a_total_within_the_tolerance_is_not_a_regression():
    now = night()
    now.rows[1] = scaled(now.rows[1], total=1.019)
    assert regressions(compare(now, night("before"), OPTS)) == []


def test_a_move_beyond_the_tolerance_that_is_not_significant_is_a_note():
    """The mean moved 3%, but the runs moved between about -7% and +13%: the 95% interval
    of the paired change reaches inside ±2%, so it is reported, not a regression."""
    now = night()
    now.rows[1] = scaled(now.rows[1], total=1.03, noise=0.05)
    findings = compare(now, night("before"), OPTS)
    assert regressions(findings) == [], regressions(findings)
    note = next(f for f in findings if f.kind == "total")
    assert "not significantly, not a regression" in note.text, note.text


def test_too_few_mazes_are_noted_not_judged():
    small = [r for r in (row("Q-learning", 4.9e6, 1.0, n=3, algorithm="q", lam=0.0),
                         row("Fast Q(0.9)", 9.2e6, 1.3, n=3))]
    now = night(rows=[small[0], scaled(small[1], total=1.2)])
    findings = compare(now, night("before", rows=small), OPTS)
    assert regressions(findings) == []
    assert any("only 3 paired maze(s), not judged" in f.text for f in findings), findings


def test_tolerance_zero_flags_any_change_and_nothing_else():
    zero = replace(OPTS, total_tolerance=0.0)
    assert regressions(compare(night(), night("before"), zero)) == []
    now = night()
    now.rows[2] = scaled(now.rows[2], total=1 + 1e-7)
    assert [f.kind for f in regressions(compare(now, night("before"), zero))] == ["total"]


def test_a_cpu_ratio_that_grew_beyond_the_tolerance_is_a_regression():
    now = night()
    now.rows[1] = scaled(now.rows[1], cpu=1.3)  # 1.3x -> 1.69x Q's time
    found = regressions(compare(now, night("before"), OPTS))
    assert len(found) == 1 and found[0].kind == "cpu" and "Fast Q(0.9)" in found[0].text


def test_a_cpu_ratio_that_grew_within_the_tolerance_is_not_a_regression():
    now = night()
    now.rows[1] = scaled(now.rows[1], cpu=1.2)
    assert regressions(compare(now, night("before"), OPTS)) == []


def test_a_slower_machine_is_not_a_cpu_regression():
    """Every row twice as slow: the ratios to Q-learning are unchanged."""
    now = night()
    now.rows[:] = [scaled(r, cpu=2.0) for r in now.rows]
    assert regressions(compare(now, night("before"), OPTS)) == []


def test_slow_mazes_shared_by_every_row_are_not_a_cpu_regression():
    """Q-learning and Fast Q(λ) both 1.8x slower on 4 mazes tonight (a busy core): the
    per-maze ratios are unchanged, though the mean times moved."""
    slow = np.where(np.arange(20) % 5 == 0, 1.8, 1.0)
    now = night()
    now.rows[:] = [row(r.system, 0, 0, algorithm=r.algorithm, lam=r.lam,
                       totals=[v for _, _, v in r.samples[vocab.M_TOTAL]],
                       cpus=np.array([v for _, _, v in r.samples[vocab.M_CPU]])
                       * (slow if r.algorithm != "pw" else 1.0)) for r in now.rows]
    assert regressions(compare(now, night("before"), OPTS)) == []


def test_runs_too_short_to_time_are_not_compared_for_cpu():
    """A smoke preset's runs take milliseconds: their CPU ratios are timer noise."""
    now, before = night(), night("before")
    now.rows[:] = [scaled(r, cpu=1e-3) for r in now.rows]
    before.rows[:] = [scaled(r, cpu=1e-3) for r in before.rows]
    now.rows[1] = scaled(now.rows[1], cpu=3.0)  # 3x: noise at 1 ms
    findings = compare(now, before, OPTS)
    assert regressions(findings) == []
    assert any("CPU-time ratios not compared" in f.text for f in findings)


def test_a_faster_system_is_not_a_regression():
    now = night()
    now.rows[2] = scaled(now.rows[2], cpu=0.4)
    assert regressions(compare(now, night("before"), OPTS)) == []


def test_a_row_that_disappeared_or_lost_runs_is_missing():
    now = night(rows=night().rows[:2])
    found = regressions(compare(now, night("before"), OPTS))
    assert [f.kind for f in found] == ["missing"] and "PW Q(0.9) is missing" in found[0].text
    fewer = night()
    fewer.rows[0] = replace(fewer.rows[0], n_runs=19)
    found = regressions(compare(fewer, night("before"), OPTS))
    assert any("Q-learning has 19 run(s)" in f.text for f in found)


def test_runs_left_out_of_the_table_are_missing_even_without_a_previous_nightly():
    partial = Selection(included=[object()] * 57, excluded=[FAILED],
                        missing=["PW Q(0.9), maze 4, seed 0"], expected=60)
    found = regressions(compare(night(selection=partial), None, OPTS))
    assert len(found) == 1 and found[0].kind == "missing"
    assert "3 run(s) missing" in found[0].text, found[0].text  # failed + no run + never recorded
    assert "maze 3" in found[0].text and "maze 4" in found[0].text


def test_a_failed_run_of_a_grid_point_the_table_has_anyway_is_not_missing():
    retried = Selection(included=[object()] * 60, excluded=[replace(FAILED, superseded=True)],
                        missing=[], expected=60)
    found = regressions(compare(night(selection=retried), night("before"), OPTS))
    assert found == [], f"a failed attempt that a later run replaced was flagged: {found}"


def test_a_night_without_any_table_is_a_regression():
    empty = nightly.empty_night("now", "2026-01-02", "grid", "none can go into Table 1")
    found = regressions(compare(empty, night("before"), OPTS))
    assert found[0].kind == "missing" and "no Table 1 at all" in found[0].text
    assert {"Q-learning is missing", "Fast Q(0.9) is missing"} <= {
        f.text.split(" (")[0] for f in found}


def test_a_changed_grid_is_noted():
    findings = compare(night(sweep_id="new"), night("before", sweep_id="old"), OPTS)
    assert any(f.kind == "grid" and "old → new" in f.text for f in findings)


def test_the_summary_says_regression_or_ok_and_what_it_compared_with():
    now = night()
    now.rows[1] = scaled(now.rows[1], total=1e6 / 9.2e6)
    findings = compare(now, night("before"), OPTS)
    text = nightly.summary_markdown(now, night("before"), findings, OPTS, preset="smoke",
                                    experiment="qlambda-nightly", tracking_uri="sqlite:///x",
                                    baseline_note="nightly `before` of 2026-01-01")
    assert text.startswith("# Nightly 2026-01-02: REGRESSION (1)")
    assert "total performance of Fast Q(0.9) moved" in text and "nightly `before`" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| Fast Q(0.9) | 20 |"))
    assert "| -89.1% [-9" in line, line
    ok = nightly.summary_markdown(night(), None, [], OPTS, preset="smoke", experiment="e",
                                  tracking_uri="u", baseline_note="the paper alone")
    assert ok.startswith("# Nightly 2026-01-02: OK") and "- none" in ok


def test_cpu_ratios_are_relative_to_q_learning():
    ratios = nightly.cpu_ratios(night().rows)
    assert ratios.keys() == {"Fast Q(0.9)", "PW Q(0.9)"}
    assert math.isclose(ratios["Fast Q(0.9)"], 1.3) and math.isclose(ratios["PW Q(0.9)"], 5.0)
    assert nightly.cpu_ratios(night().rows[1:]) == {}


# --- options ---------------------------------------------------------------------------


def test_the_nightly_composes_the_sweep_config_with_its_own_defaults():
    sweep, opts = nightly.load(["experiment=smoke", "nightly.claims_must_hold=[5,7]",
                                "nightly.date=2026-03-04"])
    assert sweep.preset == "smoke" and sweep.rerun, "a nightly must rerun every point"
    assert not sweep.report, "the nightly builds the report itself"
    assert sweep.tracking.experiment == "qlambda-nightly"
    assert opts.claims_must_hold == (5, 7) and opts.date == "2026-03-04"
    default_sweep, default_opts = nightly.load([])
    assert default_sweep.preset == "table1" and default_opts.claims_must_hold == (1, 2, 3, 5, 6)
    assert default_opts.date == time.strftime("%Y-%m-%d")


@pytest.mark.parametrize("override, key", [
    ("nightly.total_tolerance=-1", "nightly.total_tolerance"),
    ("nightly.cpu_tolerance=lots", "nightly.cpu_tolerance"),
    ("nightly.claims_must_hold=[8]", "nightly.claims_must_hold"),
    ("nightly.date=yesterday", "nightly.date"),
])
def test_bad_nightly_options_name_the_key(override, key):
    with pytest.raises(UserError, match=key.replace(".", r"\.")):
        nightly.load([override])


def test_an_unknown_nightly_key_is_rejected():
    with pytest.raises(UserError, match="nightly"):
        nightly.load(["+nightly.tolerance=0.1"])


# --- fast failures, as a user sees them ---------------------------------------------------


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_nightly(args: list[str], cwd) -> tuple[subprocess.CompletedProcess, float]:
    started = time.monotonic()
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "QLAMBDA_DEBUG")}
    env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent)  # this checkout's jobs/
    result = subprocess.run([sys.executable, "-m", "jobs.nightly", *args], cwd=cwd, env=env,
                            capture_output=True, text=True, timeout=120)
    return result, time.monotonic() - started


def assert_one_line_failure(result: subprocess.CompletedProcess, *words: str) -> None:
    assert result.returncode == 2, f"exit {result.returncode}: {result.stdout}{result.stderr}"
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, f"not one line: {result.stderr}"
    for word in words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"


def test_an_unreachable_tracking_server_fails_fast_in_one_line(tmp_path):
    uri = f"http://127.0.0.1:{closed_port()}"
    result, seconds = run_nightly(["experiment=smoke", f"tracking.uri={uri}"], tmp_path)
    assert_one_line_failure(result, uri)
    assert seconds < 30, f"took {seconds:.0f} s to notice"
    assert not (tmp_path / "qlambda-runs").exists(), "a failed nightly left files behind"


def test_an_unreachable_cluster_fails_fast_in_one_line(tmp_path):
    address = f"127.0.0.1:{closed_port()}"
    result, seconds = run_nightly(["experiment=smoke", f"cluster.address={address}"], tmp_path)
    assert_one_line_failure(result, address)
    assert seconds < 30, f"took {seconds:.0f} s to notice"


def test_a_bad_override_fails_in_one_line(tmp_path):
    result, _ = run_nightly(["experiment=nosuch"], tmp_path)
    assert_one_line_failure(result, "experiment")


def test_help_lists_the_nightly_options(tmp_path):
    result, _ = run_nightly(["--help"], tmp_path)
    assert result.returncode == 0
    for option in ("nightly.total_tolerance", "nightly.cpu_tolerance",
                   "nightly.claims_must_hold", "nightly.baseline"):
        assert option in result.stdout


def test_nan_totals_count_as_moved():
    now = night()
    now.rows[1] = replace(now.rows[1], total=Stat(math.nan, math.nan, 0), samples={})
    assert any(f.kind == "total" for f in regressions(compare(now, night("before"), OPTS)))


def test_without_q_learning_cpu_is_not_compared_and_it_says_so():
    now, before = night(rows=night().rows[1:]), night("before", rows=night().rows[1:])
    now.rows[0] = scaled(now.rows[0], cpu=70.0)
    findings = compare(now, before, OPTS)
    assert regressions(findings) == []
    assert any("no Q-learning row" in f.text for f in findings)
