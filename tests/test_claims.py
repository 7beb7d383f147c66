"""The seven claims on hand-made Table 1 rows: each verdict at and around its threshold,
and N/A (never PASS) when the systems a claim speaks of are not in the sweep."""

from __future__ import annotations

import math

import pytest

from jobs import claims
from jobs.claims import FAIL, NA, PASS
from jobs.schema import system_name
from jobs.stats import Row, Stat

PAPER_BETA = {0.0: 0.0, 0.5: 0.0, 0.7: 0.1, 0.9: 0.2, 0.95: 0.3, 0.99: 0.4}


def row(algorithm, lam, *, cpu, total, final=41_000.0, optimum=41_600.0, n=20,
        total_std=300_000.0, beta=None, label=None) -> Row:
    system = system_name(algorithm, lam)
    beta = PAPER_BETA[lam] if beta is None else beta
    return Row(system=label or system, base_system=system, algorithm=algorithm, lam=lam,
               beta=beta, n_runs=n, n_mazes=n, n_seeds=1,
               final=Stat(final, 500.0, n), total=Stat(total, total_std, n),
               cpu=Stat(cpu, cpu * 0.05, n), optimum=Stat(optimum, 0.0, n),
               updates_per_step=Stat(math.nan, math.nan, 0))


def paper_like() -> list[Row]:
    """The paper's Table 1, with plausible values where its cells were lost."""
    lams = (0.5, 0.7, 0.9, 0.95, 0.99)
    totals_fast = (8.9e6, 7.9e6, 9.2e6, 9.8e6, 8.3e6)
    totals_pw = (8.9e6, 7.9e6, 9.4e6, 9.7e6, 8.2e6)
    cpu_fast = (600.0, 605.0, 608.0, 610.0, 620.0)
    cpu_pw = (1300.0, 1700.0, 2300.0, 2900.0, 3800.0)
    rows = [row("q", 0.0, cpu=390.0, total=4.5e6, final=41_500.0)]
    rows += [row("fast", lam, cpu=c, total=t, final=41_500.0)
             for lam, c, t in zip(lams, cpu_fast, totals_fast, strict=True)]
    rows += [row("pw", lam, cpu=c, total=t, final=41_200.0)
             for lam, c, t in zip(lams, cpu_pw, totals_pw, strict=True)]
    return rows


def verdicts(rows) -> dict[int, str]:
    return {c.number: c.verdict for c in claims.check_claims(rows)}


def replace_row(rows, system, **changes) -> list[Row]:
    out = []
    for r in rows:
        if r.system == system:
            algorithm, lam = r.algorithm, r.lam
            values = dict(cpu=r.cpu.mean, total=r.total.mean, final=r.final.mean,
                          optimum=r.optimum.mean, n=r.n_runs, total_std=r.total.std)
            r = row(algorithm, lam, **(values | changes))
        out.append(r)
    return out


def test_the_papers_own_table_passes_every_claim():
    result = claims.check_claims(paper_like())
    assert [c.number for c in result] == [1, 2, 3, 4, 5, 6, 7]
    assert all(c.verdict == PASS for c in result), [(c.number, c.evidence) for c in result
                                                     if c.verdict != PASS]
    assert claims.summary(result) == "7 PASS, 0 FAIL, 0 N/A"


def test_no_rows_means_every_claim_is_not_applicable():
    assert set(verdicts([]).values()) == {NA}


def test_q_learning_alone_supports_only_the_optimum_claim():
    result = verdicts([row("q", 0.0, cpu=1.0, total=1.0)])
    assert result.pop(7) == PASS, "Q-learning is one of the paper's best systems"
    assert set(result.values()) == {NA}, result


@pytest.mark.parametrize("top, verdict", [(780.0, PASS), (781.0, FAIL)])
def test_claim1_fast_cpu_spread_at_most_1_3(top, verdict):
    rows = replace_row(paper_like(), "Fast Q(0.99)", cpu=top)  # min is Fast Q(0.5): 600
    assert verdicts(rows)[1] == verdict, f"max/min = {top / 600:.4f}"


def test_claim2_pw_cpu_must_rise_at_every_step_of_lambda():
    rows = replace_row(paper_like(), "PW Q(0.95)", cpu=2200.0)  # below PW Q(0.9)'s 2300
    assert verdicts(rows)[2] == FAIL
    only_one = [r for r in paper_like() if r.system != "PW Q(0.5)" and r.algorithm == "pw"][:1]
    assert verdicts(only_one)[2] == NA, "one PW λ cannot show growth"


@pytest.mark.parametrize("pw_cpu, verdict", [(2441.0, PASS), (2440.0, FAIL)])
def test_claim3_pw_over_fast_at_0_95_more_than_4(pw_cpu, verdict):
    rows = replace_row(paper_like(), "PW Q(0.95)", cpu=pw_cpu)
    rows = replace_row(rows, "PW Q(0.99)", cpu=3800.0)
    assert verdicts(rows)[3] == verdict, f"ratio {pw_cpu / 610:.4f}"
    without_pw = [r for r in rows if r.system != "PW Q(0.95)"]
    assert verdicts(without_pw)[3] == NA


@pytest.mark.parametrize("fast_cpu, verdict", [(780.0, PASS), (781.0, FAIL)])
def test_claim4_fast_at_most_twice_q_learning(fast_cpu, verdict):
    rows = replace_row(paper_like(), "Fast Q(0.99)", cpu=fast_cpu)  # Q-learning: 390
    assert verdicts(rows)[4] == verdict


def test_claim5_every_high_lambda_beats_q_learning_in_total():
    rows = replace_row(paper_like(), "PW Q(0.99)", total=4.5e6)  # equal is not higher
    assert verdicts(rows)[5] == FAIL
    low_only = [r for r in paper_like() if r.lam < 0.9]
    assert verdicts(low_only)[5] == NA, "no λ ≥ 0.9 in the sweep"


def test_claim6_fast_and_pw_totals_within_pooled_std():
    rows = replace_row(paper_like(), "PW Q(0.9)", total=9.2e6 + 310_000.0)  # pooled std 300K
    assert verdicts(rows)[6] == FAIL
    rows = replace_row(paper_like(), "PW Q(0.9)", total=9.2e6 + 290_000.0)
    assert verdicts(rows)[6] == PASS
    single = [row("fast", 0.9, cpu=1.0, total=1.0, n=1), row("pw", 0.9, cpu=1.0, total=2.0, n=1)]
    assert verdicts(single)[6] == NA, "two single runs have no pooled std"


def test_claim7_best_systems_within_5_percent_of_optimum():
    optimum = 41_600.0
    rows = replace_row(paper_like(), "Q-learning", final=0.95 * optimum)
    assert verdicts(rows)[7] == PASS
    rows = replace_row(paper_like(), "Q-learning", final=0.95 * optimum - 1)
    assert verdicts(rows)[7] == FAIL
    others = [r for r in paper_like() if r.system not in claims.BEST_SYSTEMS]
    assert verdicts(others)[7] == NA, "none of the paper's best systems in the sweep"


def test_in_a_lambda_beta_grid_the_papers_beta_speaks_for_its_lambda():
    rows = paper_like()
    # a second Fast Q(0.95) with another β that is far slower: claims 1, 3 and 4 must use
    # the paper's β = 0.3 row, not this one
    rows.append(row("fast", 0.95, cpu=5000.0, total=1.0, beta=0.0,
                    label="Fast Q(0.95), β=0.0"))
    assert verdicts(rows) == verdicts(paper_like())
