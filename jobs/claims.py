"""The paper's seven claims about Table 1, each checked against our rows: PASS, FAIL or N/A.

A claim is N/A (never PASS) when the systems it speaks of are not in the sweep. Every
check compares means over the runs of Table 1 (``jobs.stats.Row``); the evidence line
gives the numbers so a reader can judge a verdict without rerunning anything.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from jobs.paper import load_table
from jobs.stats import Row, pooled_std
from jobs.tables import format_quantity

PASS, FAIL, NA = "PASS", "FAIL", "N/A"

FAST_CPU_SPREAD = 1.3  # claim 1: max/min of Fast Q(λ)'s CPU time across λ
FAST_OVER_PW = 4.0  # claim 3: PW's time over Fast's at λ = 0.95 must exceed this
FAST_OVER_Q = 2.0  # claim 4: Fast's time over Q-learning's must not exceed this
HIGH_LAMBDA = 0.9  # claim 5: Q(λ) with λ at least this beats Q-learning in total
OPTIMUM_SHARE = 0.95  # claim 7: the best systems' final >= this share of the optimum
BEST_SYSTEMS = ("Q-learning", "Fast Q(0.95)", "PW Q(0.95)")  # the paper's best finals


@dataclass(frozen=True)
class Claim:
    number: int
    statement: str  # the paper's claim in its words
    test: str  # what we check
    verdict: str  # PASS, FAIL or N/A
    evidence: str  # the numbers behind the verdict, or why it is N/A
    figures: tuple[str, ...] = field(default=())  # names of the report's figures to look at

    @property
    def failed(self) -> bool:
        return self.verdict == FAIL


def canonical(rows: Sequence[Row]) -> list[Row]:
    """One row per system: where a grid has several rows of one system (a λ × β grid), the
    one with the paper's β for its λ, else the one with the most runs."""
    paper_beta = {row.system: row.beta for row in load_table().values()}
    by_system: dict[str, list[Row]] = {}
    for row in rows:
        by_system.setdefault(row.base_system, []).append(row)
    picked = []
    for system, group in by_system.items():
        matching = [r for r in group if r.beta == paper_beta.get(system)]
        picked.append(max(matching or group, key=lambda r: r.n_runs))
    return picked


def _by_algorithm(rows: Sequence[Row], algorithm: str) -> list[Row]:
    return sorted((r for r in canonical(rows) if r.algorithm == algorithm and r.lam > 0),
                  key=lambda r: r.lam)


def _row(rows: Sequence[Row], system: str) -> Row | None:
    return next((r for r in canonical(rows) if r.base_system == system), None)


def _usable(row: Row | None, metric: str) -> bool:
    return row is not None and not math.isnan(getattr(row, metric).mean)


def _verdict(ok: bool) -> str:
    return PASS if ok else FAIL


def _fmt_cpu(row: Row) -> str:
    return f"{row.system} {row.cpu.mean:.3g} s"


def claim_fast_flat(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ)'s CPU time is about the same for every λ."
    test = f"max/min of Fast Q(λ)'s mean CPU time across λ ≤ {FAST_CPU_SPREAD}"
    fast = [r for r in _by_algorithm(rows, "fast") if _usable(r, "cpu")]
    if len(fast) < 2:
        return Claim(1, statement, test, NA, "needs Fast Q(λ) at two or more λ > 0",
                     ("cpu_by_lambda", "fig4b"))
    times = [r.cpu.mean for r in fast]
    spread = max(times) / min(times) if min(times) > 0 else math.inf
    evidence = f"max/min = {spread:.2f} ({', '.join(_fmt_cpu(r) for r in fast)})"
    return Claim(1, statement, test, _verdict(spread <= FAST_CPU_SPREAD), evidence,
                 ("cpu_by_lambda", "fig4b"))


def claim_pw_grows(rows: Sequence[Row]) -> Claim:
    statement = "PW's CPU time grows with λ."
    test = "PW Q(λ)'s mean CPU time increases from each λ to the next larger one"
    pw = [r for r in _by_algorithm(rows, "pw") if _usable(r, "cpu")]
    if len(pw) < 2:
        return Claim(2, statement, test, NA, "needs PW Q(λ) at two or more λ",
                     ("cpu_by_lambda", "fig4b", "fig2"))
    rising = all(b.cpu.mean > a.cpu.mean for a, b in zip(pw, pw[1:], strict=False))
    evidence = " < ".join(_fmt_cpu(r) for r in pw) if rising else ", ".join(
        _fmt_cpu(r) for r in pw)
    return Claim(2, statement, test, _verdict(rising), evidence, ("cpu_by_lambda", "fig4b", "fig2"))


def claim_fast_beats_pw(rows: Sequence[Row]) -> Claim:
    statement = "For the best λ = 0.95, Fast Q(λ) is more than four times faster than PW."
    test = f"PW Q(0.95) mean CPU / Fast Q(0.95) mean CPU > {FAST_OVER_PW:g}"
    fast, pw = _row(rows, "Fast Q(0.95)"), _row(rows, "PW Q(0.95)")
    if not (_usable(fast, "cpu") and _usable(pw, "cpu")):
        return Claim(3, statement, test, NA, "needs both Fast Q(0.95) and PW Q(0.95)",
                     ("cpu_by_lambda", "fig4b"))
    ratio = pw.cpu.mean / fast.cpu.mean if fast.cpu.mean > 0 else math.inf
    evidence = f"PW/Fast = {ratio:.2f} ({_fmt_cpu(pw)}, {_fmt_cpu(fast)})"
    return Claim(3, statement, test, _verdict(ratio > FAST_OVER_PW), evidence,
                 ("cpu_by_lambda", "fig4b"))


def claim_fast_cheap(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ) costs little more CPU time than Q-learning."
    test = f"every Fast Q(λ)'s mean CPU / Q-learning's ≤ {FAST_OVER_Q:g}"
    q = _row(rows, "Q-learning")
    fast = [r for r in _by_algorithm(rows, "fast") if _usable(r, "cpu")]
    if not _usable(q, "cpu") or not fast or q.cpu.mean <= 0:
        return Claim(4, statement, test, NA, "needs Q-learning and at least one Fast Q(λ)",
                     ("cpu_by_lambda", "fig4b"))
    ratios = {r.system: r.cpu.mean / q.cpu.mean for r in fast}
    worst = max(ratios.values())
    evidence = f"max ratio {worst:.2f} (" + ", ".join(
        f"{s} {x:.2f}" for s, x in ratios.items()) + f"; {_fmt_cpu(q)})"
    return Claim(4, statement, test, _verdict(worst <= FAST_OVER_Q), evidence,
                 ("cpu_by_lambda", "fig4b"))


def claim_high_lambda_learns_more(rows: Sequence[Row]) -> Claim:
    statement = "Q(λ) with large λ learns faster: a higher total performance than Q-learning."
    test = f"every Q(λ ≥ {HIGH_LAMBDA:g}) system's mean total > Q-learning's mean total"
    q = _row(rows, "Q-learning")
    high = [r for r in canonical(rows) if r.algorithm in ("fast", "pw") and r.lam >= HIGH_LAMBDA
            and _usable(r, "total")]
    if not _usable(q, "total") or not high:
        return Claim(5, statement, test, NA, f"needs Q-learning and a Q(λ ≥ {HIGH_LAMBDA:g})",
                     ("perf_by_lambda", "fig4a"))
    losers = [r.system for r in high if not r.total.mean > q.total.mean]
    evidence = f"Q-learning {format_quantity(q.total.mean)}; " + ", ".join(
        f"{r.system} {format_quantity(r.total.mean)}" for r in high)
    if losers:
        evidence += f"; not above Q-learning: {', '.join(losers)}"
    return Claim(5, statement, test, _verdict(not losers), evidence, ("perf_by_lambda", "fig4a"))


def claim_fast_equals_pw(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ) and PW learn about equally well."
    test = "at every λ with both: |mean total(Fast) − mean total(PW)| ≤ their pooled std"
    pairs = []
    for fast in _by_algorithm(rows, "fast"):
        pw = next((r for r in _by_algorithm(rows, "pw") if r.lam == fast.lam), None)
        if pw is not None and _usable(fast, "total") and _usable(pw, "total"):
            pairs.append((fast, pw, pooled_std(fast.total, pw.total)))
    pairs = [p for p in pairs if not math.isnan(p[2])]
    if not pairs:
        return Claim(6, statement, test, NA,
                     "needs Fast and PW at a common λ with 3+ runs between them",
                     ("perf_by_lambda", "fig4a"))
    parts, ok = [], True
    for fast, pw, pooled in pairs:
        gap = abs(fast.total.mean - pw.total.mean)
        ok = ok and gap <= pooled
        parts.append(f"λ={fast.lam:g}: gap {format_quantity(gap)} vs pooled std "
                     f"{format_quantity(pooled)}")
    return Claim(6, statement, test, _verdict(ok), "; ".join(parts), ("perf_by_lambda", "fig4a"))


def claim_near_optimum(rows: Sequence[Row]) -> Claim:
    statement = "The best systems (Q-learning, Q(0.95)) end near the optimum."
    test = (f"mean final ≥ {OPTIMUM_SHARE:.0%} of the mean optimum (from the mazes' shortest "
            f"paths) for each of {', '.join(BEST_SYSTEMS)} present")
    best = [r for r in (_row(rows, s) for s in BEST_SYSTEMS)
            if _usable(r, "final") and _usable(r, "optimum") and r.optimum.mean > 0]
    if not best:
        return Claim(7, statement, test, NA,
                     "needs one of the paper's best systems with an optimum_final metric",
                     ("perf_by_lambda", "fig4a"))
    shares = {r.system: r.final.mean / r.optimum.mean for r in best}
    evidence = ", ".join(f"{s} {x:.1%} of optimum" for s, x in shares.items())
    ok = all(x >= OPTIMUM_SHARE for x in shares.values())
    return Claim(7, statement, test, _verdict(ok), evidence, ("perf_by_lambda", "fig4a"))


CHECKS = (claim_fast_flat, claim_pw_grows, claim_fast_beats_pw, claim_fast_cheap,
          claim_high_lambda_learns_more, claim_fast_equals_pw, claim_near_optimum)


def check_claims(rows: Sequence[Row]) -> list[Claim]:
    """All seven claims, in the paper's order."""
    return [check(rows) for check in CHECKS]


def summary(claims: Sequence[Claim]) -> str:
    """``5 PASS, 1 FAIL, 1 N/A``."""
    counts = {v: sum(c.verdict == v for c in claims) for v in (PASS, FAIL, NA)}
    return ", ".join(f"{n} {v}" for v, n in counts.items())
