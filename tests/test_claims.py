"""The seven claims as statistical tests, on hand-made per-maze data: each verdict on each
side of its bar and in between (INCONCLUSIVE), N/A when the systems a claim speaks of are not
in the sweep, INCONCLUSIVE (never PASS, never a crash) on data too small or too strange for a
test, and the paper's own Table 1, from its legible cells only.

A row's per-maze values are its mean and sd spread over the mazes by a fixed pattern: a maze
effect every row shares (the pairing) plus the row's own noise (``spread``)."""

from __future__ import annotations

import json
import math
import zlib
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats as scipy_stats

from jobs import vocab
from jobs.report import claims, formats
from jobs.report.formats import FAIL, INCONCLUSIVE, NA, PASS
from jobs.report.paper import load_table
from jobs.report.stats import Row, Stat
from jobs.vocab import system_name

PAPER_BETA = {0.0: 0.0, 0.5: 0.0, 0.7: 0.1, 0.9: 0.2, 0.95: 0.3, 0.99: 0.4}
MAZES = 20
OPTIMUM = 41_600.0


def spread(mean: float, sd: float, name: str, mazes=MAZES, shared: float = 0.6) -> np.ndarray:
    """``mazes`` values with exactly this mean, and sd close to ``sd``: a maze effect common
    to every row (weight ``shared``) plus noise of the row's own (seeded by ``name``)."""
    common = np.random.default_rng(0).standard_normal(MAZES)[:mazes]
    own = np.random.default_rng(zlib.crc32(name.encode())).standard_normal(mazes)
    z = shared * _standard(common) + math.sqrt(1 - shared**2) * _standard(own)
    return mean + sd * (z - z.mean())


def _standard(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / x.std(ddof=1) if x.size > 1 and x.std() > 0 else x * 0


def row(algorithm, lam, *, total=9e6, total_sd=3e5, final=41_000.0, final_sd=500.0,
        cpu=None, cpu_sd=None, mazes=MAZES, beta=None, label=None, values=None) -> Row:
    """A Table 1 row with one run per maze (seed 0); ``cpu`` None: no CPU times; ``values``
    overrides a metric's per-maze values."""
    system = system_name(algorithm, lam)
    per_maze = {vocab.M_TOTAL: spread(total, total_sd, system + "total", mazes),
                vocab.M_FINAL: spread(final, final_sd, system + "final", mazes),
                vocab.M_OPTIMUM: np.full(mazes, OPTIMUM)}
    if cpu is not None:
        per_maze[vocab.M_CPU] = spread(cpu, cpu * 0.05 if cpu_sd is None else cpu_sd,
                                        system + "cpu", mazes)
    per_maze |= values or {}
    samples = {m: tuple((i, 0, float(v)) for i, v in enumerate(vs)) for m, vs in per_maze.items()}
    stat = {m: Stat.of(vs) for m, vs in per_maze.items()}
    nan = Stat(math.nan, math.nan, 0)
    return Row(system=label or system, base_system=system, algorithm=algorithm,
               lam=0.0 if algorithm == "q" else lam,
               beta=PAPER_BETA.get(lam, 0.0) if beta is None else beta, n_runs=mazes,
               n_mazes=mazes, n_seeds=1, final=stat[vocab.M_FINAL],
               total=stat[vocab.M_TOTAL], cpu=stat.get(vocab.M_CPU, nan),
               optimum=stat[vocab.M_OPTIMUM], updates_per_step=nan, samples=samples)


def verdicts(rows) -> dict[int, str]:
    return {c.number: c.verdict for c in claims.check_claims(rows)}


def claim(rows, number) -> formats.Claim:
    return claims.CHECKS[number - 1](rows)


# --- the paper's own Table 1 ----------------------------------------------------------------


def paper_rows() -> list[Row]:
    """The paper's rows: its means and sds, and a CPU time only where its cell is legible."""
    out = []
    for paper in load_table().values():
        cpu = None if paper.time.lost else dict(cpu=paper.time.mean, cpu_sd=paper.time.std)
        out.append(row(paper.algorithm, paper.lam, total=paper.total.mean,
                       total_sd=paper.total.std, final=paper.final.mean,
                       final_sd=paper.final.std, **(cpu or {})))
    return out


def test_the_papers_table_from_its_legible_cells():
    result = {c.number: c for c in claims.check_claims(paper_rows())}
    assert [c for c in result] == [1, 2, 3, 4, 5, 6, 7]
    got = {n: c.verdict for n, c in result.items()}
    # 1: only Fast Q(0.95)'s time survived; 3: PW Q(0.95)'s was lost: nothing to test
    assert got[1] == INCONCLUSIVE and got[3] == INCONCLUSIVE, got
    assert "only 0 maze(s)" in result[3].evidence
    assert got[2] == PASS, result[2].evidence  # 1300 -> 2300 -> 3800 s
    # 4: the bar is the paper's own ratio, 610 / 390: its own data sits on it
    assert got[4] == INCONCLUSIVE, result[4].evidence
    assert math.isclose(result[4].statistic, 610 / 390, rel_tol=0.02)
    assert got[5] == PASS and got[6] == PASS and got[7] == PASS, got


def test_claim4s_bar_is_the_papers_legible_ratio():
    table = load_table()
    fast, q = table["Fast Q(0.95)"].time.mean, table["Q-learning"].time.mean
    assert claims.PAPER_FAST_OVER_Q == fast / q
    assert table["Fast Q(0.9)"].time.lost, "test_claims must not need the paper's lost cells"


# --- not applicable, and too little data ------------------------------------------------------


def test_no_rows_means_every_claim_is_not_applicable():
    assert set(verdicts([]).values()) == {NA}


def test_q_learning_alone_makes_every_claim_not_applicable():
    assert set(verdicts([row("q", 0.0, cpu=0.1)]).values()) == {NA}


def full_grid(mazes=MAZES, **changes) -> list[Row]:
    """Q-learning, Fast and PW at the five λ, learning and timed like the paper says."""
    totals = {0.5: 8.9e6, 0.7: 9.5e6, 0.9: 9.4e6, 0.95: 9.8e6, 0.99: 8.6e6}
    rows = [row("q", 0.0, total=4.8e6, final=41_500.0, cpu=0.100, mazes=mazes)]
    for algorithm, cpu in (("fast", lambda lam: 0.140), ("pw", lambda lam: 0.2 / (1.05 - lam))):
        for lam, total in totals.items():
            rows.append(row(algorithm, lam, total=total, cpu=cpu(lam), mazes=mazes,
                            final=41_500.0 if lam == 0.95 else 41_000.0))
    return [replace_row_values(r, changes.get(r.system)) for r in rows]


def replace_row_values(r: Row, changed: dict | None) -> Row:
    if not changed:
        return r
    args = dict(total=r.total.mean, total_sd=r.total.std, final=r.final.mean,
                final_sd=r.final.std, cpu=r.cpu.mean if r.samples.get(vocab.M_CPU) else None,
                mazes=r.n_mazes)
    return row(r.algorithm, r.lam, **(args | changed))


def test_the_grid_passes_every_claim():
    got = verdicts(full_grid())
    assert got == {1: PASS, 2: PASS, 3: PASS, 4: PASS, 5: PASS, 6: PASS, 7: PASS}, got


@pytest.mark.parametrize("mazes", [1, 2, 4])
def test_fewer_than_five_mazes_is_inconclusive_with_the_reason(mazes):
    result = claims.check_claims(full_grid(mazes=mazes))
    for c in result:
        assert c.verdict == INCONCLUSIVE, (c.number, c.verdict, c.evidence)
        assert f"a test needs {claims.MIN_MAZES}" in c.evidence, c.evidence
    assert f"only {mazes} maze(s) with paired runs" in result[0].evidence


def test_five_mazes_are_enough_for_a_verdict():
    assert INCONCLUSIVE not in {claim(full_grid(mazes=5), n).verdict for n in (2, 3)}


def test_rows_of_different_mazes_have_no_pairs():
    rows = full_grid()
    q = rows[0]
    moved = replace(q, samples={m: tuple((maze + 100, s, v) for maze, s, v in vs)
                                for m, vs in q.samples.items()})
    result = {c.number: c for c in claims.check_claims([moved] + rows[1:])}
    assert result[4].verdict == INCONCLUSIVE and "only 0 maze(s)" in result[4].evidence
    assert result[5].verdict == INCONCLUSIVE


def test_strange_data_gives_a_verdict_or_inconclusive_never_an_error():
    rows = full_grid()
    constant = [row(r.algorithm, r.lam, total=r.total.mean, total_sd=0.0, final=41_000.0,
                    final_sd=0.0, cpu=0.1, cpu_sd=0.0) for r in rows]
    got = verdicts(constant)  # zero variance everywhere: intervals of zero width
    assert got[1] == PASS and got[4] == PASS and got[6] == PASS, got  # Fast = PW exactly
    assert got[2] == FAIL and got[3] == FAIL, got  # PW as fast as Fast, exactly
    negative = full_grid(**{"Q-learning": dict(total=-1e5, total_sd=1e4)})
    c5 = claim(negative, 5)
    assert c5.verdict == INCONCLUSIVE and "not positive" in c5.evidence
    nan = [replace(r, samples={m: tuple((a, b, math.nan) for a, b, _ in vs)
                               for m, vs in r.samples.items()}) for r in rows]
    assert set(verdicts(nan).values()) <= {INCONCLUSIVE, NA}, verdicts(nan)
    empty = [replace(r, samples={}) for r in rows]
    assert set(verdicts(empty).values()) <= {INCONCLUSIVE, NA}, verdicts(empty)


# --- claims 1-4: CPU time, per-maze paired ratios ------------------------------------------


@pytest.mark.parametrize("slowest, verdict", [(0.150, PASS), (0.182, INCONCLUSIVE),
                                              (0.240, FAIL)])
def test_claim1_fast_cpu_spread_against_1_3(slowest, verdict):
    rows = full_grid(**{"Fast Q(0.99)": dict(cpu=slowest)})  # the others take 0.140 s
    c = claim(rows, 1)
    assert c.verdict == verdict, c.evidence
    assert c.low <= c.statistic <= c.high and math.isclose(c.statistic, slowest / 0.140,
                                                           rel_tol=0.05)


def test_claim2_pw_must_grow_at_every_step():
    flat = full_grid(**{"PW Q(0.95)": dict(cpu=0.2 / 0.15)})  # = PW Q(0.9)'s time
    assert claim(flat, 2).verdict == INCONCLUSIVE
    falling = full_grid(**{"PW Q(0.95)": dict(cpu=0.9)})  # below PW Q(0.9)'s 1.33 s
    c = claim(falling, 2)
    assert c.verdict == FAIL and "PW Q(0.95) / PW Q(0.9)" in c.evidence
    assert verdicts([r for r in full_grid() if r.system != "PW Q(0.5)"
                     and r.algorithm == "pw"][:1])[2] == NA, "one PW λ cannot grow"


@pytest.mark.parametrize("pw_cpu, verdict", [(0.70, PASS), (0.56, INCONCLUSIVE),
                                             (0.40, FAIL)])
def test_claim3_pw_over_fast_at_0_95_more_than_4(pw_cpu, verdict):
    rows = full_grid(**{"PW Q(0.95)": dict(cpu=pw_cpu), "PW Q(0.99)": dict(cpu=5.0)})
    assert claim(rows, 3).verdict == verdict  # Fast Q(0.95): 0.140 s, so the ratio is pw_cpu / 0.14
    without_pw = [r for r in rows if r.system != "PW Q(0.95)"]
    assert claim(without_pw, 3).verdict == NA


@pytest.mark.parametrize("fast_cpu, verdict", [(0.140, PASS), (0.156, INCONCLUSIVE),
                                               (0.200, FAIL)])
def test_claim4_fast_at_most_the_papers_ratio_to_q_learning(fast_cpu, verdict):
    rows = full_grid(**{"Fast Q(0.99)": dict(cpu=fast_cpu)})  # Q-learning: 0.100 s
    c = claim(rows, 4)
    assert c.verdict == verdict, c.evidence
    if verdict != PASS:
        assert c.evidence.count("Fast Q(0.99) / Q-learning") == 1


def test_cpu_claims_use_the_per_maze_ratios_not_the_means():
    """Q-learning's times bimodal across mazes (4 of 20 mazes 1.8x slower) and Fast Q(λ)'s
    with them: the per-maze ratio is the same 1.4 on every maze, which the mean ratio
    (dragged by the slow mazes' weight) hides and the paired ratio shows."""
    slow = np.where(np.arange(MAZES) % 5 == 0, 1.8, 1.0)
    q_times = 0.1 * slow
    rows = full_grid()
    rows[0] = row("q", 0.0, total=4.8e6, final=41_500.0, values={vocab.M_CPU: q_times})
    rows = [row(r.algorithm, r.lam, total=r.total.mean, final=r.final.mean,
                values={vocab.M_CPU: 0.14 * slow}) if r.algorithm == "fast" else r
            for r in rows]
    c = claim(rows, 4)
    assert c.verdict == PASS and math.isclose(c.statistic, 1.4) and math.isclose(c.high, 1.4)


# --- claim 5: larger λ learns much faster ---------------------------------------------------


def test_claim5_every_high_lambda_at_least_1_5_times_q_learning():
    close = full_grid(**{"PW Q(0.99)": dict(total=1.5 * 4.8e6)})
    c = claim(close, 5)
    assert c.verdict == INCONCLUSIVE and "PW Q(0.99) / Q-learning" in c.evidence
    low = full_grid(**{"PW Q(0.99)": dict(total=1.2 * 4.8e6)})
    assert claim(low, 5).verdict == FAIL
    just_above_old_test = full_grid(**{"PW Q(0.99)": dict(total=4.81e6)})
    assert claim(just_above_old_test, 5).verdict == FAIL, "4.81M against 4.80M is not much faster"
    assert claim([r for r in full_grid() if r.lam < 0.9], 5).verdict == NA, "no λ ≥ 0.9"


def test_claim5_compares_the_large_lambdas_with_lambda_0_5():
    below = full_grid(**{"Fast Q(0.95)": dict(total=8.5e6)})  # under Fast Q(0.5)'s 8.9M
    c = claim(below, 5)
    assert c.verdict == FAIL and "Fast Q(0.95) / Fast Q(0.5)" in c.evidence, c.evidence
    # λ = 0.99 below λ = 0.5, as in the paper's own table: reported, not failed
    c = claim(full_grid(**{"Fast Q(0.99)": dict(total=8.3e6)}), 5)
    assert c.verdict == PASS and "Fast Q(0.99) / Fast Q(0.5)" in c.evidence
    assert "reported" in c.evidence


# --- claim 6: equivalence of Fast and PW ------------------------------------------------------


def test_claim6_equal_totals_are_equivalent():
    c = claim(full_grid(), 6)
    assert c.verdict == PASS and "TOST p" in c.evidence and c.kind == "share"


def test_claim6_a_gap_beyond_the_margin_fails():
    c = claim(full_grid(**{"PW Q(0.9)": dict(total=9.4e6 * 1.12)}), 6)
    assert c.verdict == FAIL and "λ=0.9" in c.evidence and c.high < -0.05


def test_claim6_a_gap_near_the_margin_is_inconclusive():
    c = claim(full_grid(**{"PW Q(0.99)": dict(total=8.6e6 * 1.05)}), 6)
    assert c.verdict == INCONCLUSIVE, c.evidence


def test_claim6_a_significant_small_gap_is_still_equivalent():
    """The issue's λ = 0.99 case: a paired t test finds the gap (p ≈ 0.03), but within ±5%
    the two learn about equally well; equivalence is what the claim asserts."""
    fast = row("fast", 0.99, total=8.6e6, total_sd=3e5)
    pw = row("pw", 0.99, total=8.6e6 * 0.98, total_sd=3e5)
    a = np.array([v for _, _, v in fast.samples[vocab.M_TOTAL]])
    b = np.array([v for _, _, v in pw.samples[vocab.M_TOTAL]])
    assert scipy_stats.ttest_rel(a, b).pvalue < 0.05
    assert claim([fast, pw], 6).verdict == PASS


def test_claim6_more_mazes_make_equivalence_easier_to_show_not_noise():
    """The old rule (gap within the pooled sd) got easier with noise; TOST gets harder."""
    noisy = claim(full_grid(**{"PW Q(0.9)": dict(total=9.4e6 * 1.03, total_sd=1.2e6)}), 6)
    quiet = claim(full_grid(**{"PW Q(0.9)": dict(total=9.4e6 * 1.03, total_sd=2e5)}), 6)
    assert noisy.verdict == INCONCLUSIVE and quiet.verdict == PASS


# --- claim 7: the best final performance ------------------------------------------------------


def test_claim7_a_row_significantly_above_a_best_system_fails():
    """As in sweep 7311eed6: Fast Q(0.95) ranks 8th of 11 by final performance."""
    rows = full_grid(**{"Fast Q(0.95)": dict(final=39_800.0)})
    c = claim(rows, 7)
    assert c.verdict == FAIL and "− Fast Q(0.95)" in c.evidence.split(";")[1], c.evidence
    assert "Holm p" in c.evidence and c.statistic > 0


def test_claim7_best_systems_on_top_pass_and_a_close_call_is_inconclusive():
    assert claim(full_grid(), 7).verdict == PASS
    rows = full_grid(**{"PW Q(0.7)": dict(final=42_200.0, final_sd=2_000.0)})
    c = claim(rows, 7)
    assert c.verdict == INCONCLUSIVE, c.evidence


def test_claim7_is_not_applicable_without_a_best_system():
    others = [r for r in full_grid() if r.system not in claims.BEST_SYSTEMS]
    assert claim(others, 7).verdict == NA


# --- reporting ----------------------------------------------------------------------------------


def test_every_verdict_carries_its_statistic_interval_and_parts():
    for c in claims.check_claims(full_grid()):
        assert c.low <= c.statistic <= c.high, (c.number, c.statistic, c.low, c.high)
        assert c.parts and c.headline != "–"
        record = json.loads(json.dumps(claims.as_record(c)))
        assert record["verdict"] == c.verdict and record["interval"] == c.headline
        assert len(record["parts"]) == len(c.parts)


def test_summary_counts_every_verdict():
    result = claims.check_claims(full_grid(mazes=3)[:3])
    assert formats.summary(result).endswith("N/A")
    assert "INCONCLUSIVE" in formats.summary(result)


def test_in_a_lambda_beta_grid_the_papers_beta_speaks_for_its_lambda():
    rows = full_grid()
    # a second Fast Q(0.95) with another β that is far slower: claims 1, 3 and 4 must use
    # the paper's β = 0.3 row, not this one
    rows.append(row("fast", 0.95, cpu=5.0, total=1.0, beta=0.0, label="Fast Q(0.95), β=0.0"))
    assert verdicts(rows) == verdicts(full_grid())


def test_every_bar_is_named_with_a_reason():
    source = open(claims.__file__, encoding="utf-8").read()
    for name in ("ALPHA", "MIN_MAZES", "FAST_CPU_SPREAD", "PW_GROWTH", "FAST_OVER_PW",
                 "PAPER_FAST_OVER_Q", "MUCH_FASTER", "ABOVE_SMALL", "EQUIVALENCE_MARGIN",
                 "FINAL_MARGIN_SHARE", "BEST_SYSTEMS"):
        line = next(ln for ln in source.splitlines() if ln.startswith(f"{name} = "))
        assert "#" in line, f"{name} has no reason beside it"
