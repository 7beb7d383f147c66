"""The paper's seven claims about Table 1, each decided by a stated test: PASS, FAIL,
INCONCLUSIVE or N/A.

The paper's words (Sect. 4, Results): "larger values of λ increase performance much faster
than smaller values, although the final performances are best for standard Q-learning and
Q(.95). [...] fast Q(λ) is not much more time-consuming than standard Q-learning, whereas
PW's Q(λ) consumes a lot of CPU time for large λ. [...] Q(.95) led to the largest cumulative
reward [...] for this best value λ = .95, fast Q(λ) was more than four times faster than
PW's Q(λ)", and "results with PW's Q(λ) are very similar".

How every claim is decided:

- Runs are paired by maze and seed, a maze's seeds averaged: the maze is the unit
  (``jobs.report.stats``), and a claim needs MIN_MAZES mazes with runs of every row it compares;
  with fewer it is INCONCLUSIVE and says so, never PASS.
- Each comparison (a "part": one λ, one pair of rows) has a statistic and its 95% interval:
  CPU ratios are geometric means of per-maze ratios with a bootstrap interval (mazes
  resampled jointly for the rows compared), performance ratios are ratios of means with a
  bootstrap interval, differences of performance have paired t intervals
  (``scipy.stats.ttest_1samp`` / ``ttest_rel``).
- A part PASSes when its whole interval is on the claim's side of its bar, FAILs when its
  whole interval is on the other side, and is INCONCLUSIVE when the interval straddles the
  bar. A claim about every λ PASSes only if every part does (an intersection-union test:
  no correction needed for PASS), FAILs if any part FAILs, and is otherwise INCONCLUSIVE.
- A claim is N/A when the systems it speaks of are not in the sweep.

Every bar and margin is below, with its reason, fixed before any data was looked at; a
claim that FAILs on our data is reported as failing, never re-tuned.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace

import numpy as np

from jobs import vocab
from jobs.report import stats
from jobs.report.formats import (
    _DIFF,
    FAIL,
    FORMATS,
    INCONCLUSIVE,
    NA,
    PASS,
    Claim,
    Part,
    format_quantity,
    interval_text,
    json_safe,
)
from jobs.report.paper import load_table
from jobs.report.stats import (
    CONFIDENCE,
    Row,
    geometric_ratio,
    holm,
    log_or_nan,
    paired_by_maze,
    ratio_of_means,
    signed_rank_pvalue,
    t_interval,
    t_pvalue,
)

# --- the bars and margins, each with its reason ------------------------------------------
ALPHA = 0.05  # the error rate of every test: the 95% intervals shown beside each verdict
assert math.isclose(1 - ALPHA, CONFIDENCE), "the claims' α and the intervals' level disagree"
MIN_MAZES = stats.MIN_MAZES  # fewer mazes with paired runs (5): INCONCLUSIVE. A t interval
# of 4 mazes is ±3.2 standard errors wide, a bootstrap of 4 has 35 distinct resamples.
FAST_CPU_SPREAD = 1.3  # claim 1, "about the same for every λ": Fast Q(λ)'s slowest λ within
# 30% of its fastest. The paper gives no Fast time but λ = 0.95's; its PW times, which it
# calls growing, rise 1.77x from λ = 0.5 to 0.9 and 2.9x over all λ.
PW_GROWTH = 1.0  # claim 2, "grows with λ": each larger λ slower than the next smaller one
FAST_OVER_PW = 4.0  # claim 3: "more than four times faster" at λ = 0.95, the paper's number
PAPER_FAST_OVER_Q = 610.0 / 390.0  # claim 4, "not much more time-consuming": Fast Q(0.95)'s
# 610 s over Q-learning's 390 s, the paper's only legible pair (1.56). "Little more" is taken
# to mean: no more than the paper's own ratio, what its authors called not much more. It
# applies to every λ, as claim 1 says Fast Q(λ)'s time does not depend on λ.
MUCH_FASTER = 1.5  # claim 5, "much faster": a λ >= 0.9 row's total performance at least
# 1.5x Q-learning's (the paper's are 1.8-2.2x; 1.5 is half of the way from equal to 2x).
HIGH_LAMBDA = 0.9  # claim 5: "larger values of λ" are λ >= 0.9, the paper's large ones
SMALL_LAMBDA = 0.5  # claim 5: the smaller λ the large ones are compared with (Figure 4A)
ABOVE_SMALL = (0.9, 0.95)  # claim 5: the large λ whose totals must exceed λ = 0.5's. Not
# 0.99: the paper's own Table 1 puts Q(0.99) below Q(0.5) (8.3M, 8.2M against 8.9M), so its
# words cannot mean every λ >= 0.9; 0.99 against 0.5 is reported, not tested.
EQUIVALENCE_MARGIN = 0.05  # claim 6, "about equally well": Fast and PW totals equivalent
# within ±5% of their mean total (TOST). The paper's Fast/PW gaps are at most 2.2%
# (9.2M/9.4M), its neighbouring λ rows differ by 6% or more (9.2M, 9.8M): a margin between.
BEST_SYSTEMS = ("Q-learning", "Fast Q(0.95)")  # claim 7: "best for standard Q-learning and
# Q(.95)"; Q(.95) is Fast's (Figure 4A is Fast Q(λ); its 41.5K ties Q-learning's, the
# table's two largest finals; PW Q(0.95)'s ~41.2K is not a best even in the paper)
FINAL_MARGIN_SHARE = 0.025  # claim 7: a best system is shown best when no row beats it by
# more than 2.5% of the optimum (~1.0K of ~41.6K): one goal (1,001 reward) in the final
# window, the unit the final performance is counted in.
LAMBDA_BEST = 0.95  # the paper's best λ (claims 3 and 5)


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


def _has(row: Row | None, metric: str) -> bool:
    return row is not None and bool(row.samples.get(metric))


def _part_text(part: Part, fmt: Callable) -> str:
    mark = part.verdict if part.decides else "reported"
    if math.isnan(part.statistic):
        return f"{part.label}: {mark} ({part.detail})"
    body = f"{part.label} {interval_text(part.statistic, part.low, part.high, fmt)}"
    tail = f"; {part.detail}" if part.detail else ""
    return f"{body} {mark} ({part.n_mazes} mazes{tail})"


# --- verdicts -------------------------------------------------------------------------------


def too_few(label: str, n: int, what: str) -> Part:
    """A comparison without enough paired runs: INCONCLUSIVE, with the reason."""
    return Part(label, math.nan, math.nan, math.nan, INCONCLUSIVE, n,
                f"only {n} maze(s) with paired runs of {what}; a test needs {MIN_MAZES}")


def at_least(low: float, high: float, bar: float, strict: bool = False) -> tuple[str, float]:
    """The statistic must be above ``bar`` (``strict``: more than): PASS if the whole
    interval is, FAIL if none of it is, INCONCLUSIVE between; and the slack."""
    if math.isnan(low) or math.isnan(high):
        return INCONCLUSIVE, math.nan
    passed = low > bar if strict else low >= bar
    failed = high <= bar if strict else high < bar
    return (PASS if passed else FAIL if failed else INCONCLUSIVE), low - bar


def at_most(low: float, high: float, bar: float) -> tuple[str, float]:
    """The statistic must be at most ``bar``."""
    if math.isnan(low) or math.isnan(high):
        return INCONCLUSIVE, math.nan
    return (PASS if high <= bar else FAIL if low > bar else INCONCLUSIVE), bar - high


def combine(parts: Sequence[Part]) -> tuple[str, Part | None]:
    """Every deciding part PASSes: PASS; one FAILs: FAIL; else INCONCLUSIVE. And the part
    that decided: the first FAIL, else the first INCONCLUSIVE, else the one nearest its bar."""
    deciding = [p for p in parts if p.decides]
    if not deciding:
        return INCONCLUSIVE, None
    for verdict in (FAIL, INCONCLUSIVE):
        hit = next((p for p in deciding if p.verdict == verdict), None)
        if hit is not None:
            return verdict, hit
    return PASS, min(deciding, key=lambda p: math.inf if math.isnan(p.slack) else p.slack)


def decide(number: int, statement: str, test: str, parts: Sequence[Part],
           figures: tuple[str, ...], kind: str = "ratio", prefix: str = "") -> Claim:
    """The claim from its parts: the verdict (``combine``), the evidence (``prefix``, then
    every part, or one line when no part had enough mazes) and the deciding statistic."""
    verdict, head = combine(parts)
    untested = {p.n_mazes for p in parts if math.isnan(p.statistic) and p.n_mazes < MIN_MAZES}
    if len(parts) > 1 and len(untested) == 1 and all(math.isnan(p.statistic) for p in parts):
        body = (f"only {untested.pop()} maze(s) with paired runs of the rows compared "
                f"({', '.join(p.label for p in parts)}); a test needs {MIN_MAZES}")
    else:
        body = "; ".join(_part_text(p, FORMATS[kind]) for p in parts)
    context = prefix.strip()
    return Claim(number, statement, test, verdict, f"{context} {body}" if context else body,
                 figures, head.statistic if head else math.nan,
                 head.low if head else math.nan, head.high if head else math.nan,
                 tuple(parts), kind, context)


def not_applicable(number: int, statement: str, test: str, why: str,
                   figures: tuple[str, ...]) -> Claim:
    return Claim(number, statement, test, NA, why, figures)


# --- the statistics of one comparison ------------------------------------------------------


def cpu_ratio(label: str, num: Row, den: Row, bar: float,
              rule: Callable[[float, float, float], tuple[str, float]], detail: str) -> Part:
    """The geometric mean over mazes of num's CPU time over den's (paired by maze and seed),
    with its bootstrap interval, judged by ``rule`` against ``bar``."""
    ratio = geometric_ratio(num.paired(vocab.M_CPU), den.paired(vocab.M_CPU))
    if ratio.n < MIN_MAZES:
        return too_few(label, ratio.n, f"{num.system} and {den.system} timed here")
    verdict, slack = rule(ratio.low, ratio.high, bar)
    return Part(label, ratio.value, ratio.low, ratio.high, verdict, ratio.n, detail,
                slack=slack)


def total_ratio(label: str, num: Row, den: Row, bar: float, strict: bool, detail: str,
                decides: bool = True) -> Part:
    """num's mean total performance over den's, paired by maze and seed, with its bootstrap
    interval; it must be at least ``bar`` (``strict``: more than)."""
    ratio = ratio_of_means(num.paired(vocab.M_TOTAL), den.paired(vocab.M_TOTAL))
    if ratio.n < MIN_MAZES:
        return replace(too_few(label, ratio.n, f"{num.system} and {den.system}"),
                       decides=decides)
    if math.isnan(ratio.value):
        return Part(label, math.nan, math.nan, math.nan, INCONCLUSIVE, ratio.n,
                    f"{den.system}'s mean total is not positive: a ratio means nothing",
                    decides)
    verdict, slack = at_least(ratio.low, ratio.high, bar, strict)
    return Part(label, ratio.value, ratio.low, ratio.high, verdict, ratio.n, detail,
                decides, slack)


# --- claims 1-4: CPU time ------------------------------------------------------------------


CPU_FIGURES = ("cpu_by_lambda", "fig4b")
PERF_FIGURES = ("perf_by_lambda", "fig4a")


def _cpu_rows(rows: Sequence[Row], algorithm: str) -> tuple[list[Row], list[Row], str]:
    """The rows of ``algorithm`` (by λ) with CPU times timed here, those without (all their
    runs timed elsewhere: in the sweep, not absent), and a note naming the latter."""
    present = _by_algorithm(rows, algorithm)
    timed = [r for r in present if _has(r, vocab.M_CPU)]
    untimed = [r for r in present if r not in timed]
    note = (f"left out, no CPU time timed here: {', '.join(r.system for r in untimed)}."
            if untimed else "")
    return timed, present, note


def _too_few_rows(label: str, what: str) -> Part:
    return Part(label, math.nan, math.nan, math.nan, INCONCLUSIVE, 0,
                f"{what} with CPU times timed here: nothing to compare")


def claim_fast_flat(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ)'s CPU time is about the same for every λ."
    test = ("every pair of λ: the slower Fast Q(λ) over the faster, geometric mean of the "
            "per-maze CPU ratios (runs timed here), 95% bootstrap interval ≤ "
            f"{FAST_CPU_SPREAD:g}, i.e. max/min over λ ≤ {FAST_CPU_SPREAD:g}")
    fast, present, note = _cpu_rows(rows, "fast")
    if len(present) < 2:
        return not_applicable(1, statement, test, "needs Fast Q(λ) at two or more λ > 0",
                              CPU_FIGURES)
    parts = []
    for i, a in enumerate(fast):
        for b in fast[i + 1:]:
            x, y = paired_by_maze(a.paired(vocab.M_CPU), b.paired(vocab.M_CPU),
                                  transform=log_or_nan)
            slow, quick = (a, b) if x.size and x.mean() >= y.mean() else (b, a)
            parts.append(cpu_ratio(f"{slow.system} / {quick.system}", slow, quick,
                                   FAST_CPU_SPREAD, at_most, ""))
    parts.sort(key=lambda p: -p.statistic if math.isfinite(p.statistic) else math.inf)
    parts = parts or [_too_few_rows("Fast Q(λ) across λ", "fewer than two Fast Q(λ)")]
    return decide(1, statement, test, parts, CPU_FIGURES, prefix=note)


def claim_pw_grows(rows: Sequence[Row]) -> Claim:
    statement = "PW's CPU time grows with λ."
    test = ("each PW Q(λ) over the PW Q(λ) of the next smaller λ (of those timed here): "
            f"geometric mean of the per-maze CPU ratios, 95% bootstrap interval > {PW_GROWTH:g}")
    pw, present, note = _cpu_rows(rows, "pw")
    if len(present) < 2:
        return not_applicable(2, statement, test, "needs PW Q(λ) at two or more λ",
                              CPU_FIGURES + ("fig2",))
    parts = [cpu_ratio(f"{b.system} / {a.system}", b, a, PW_GROWTH,
                       lambda lo, hi, bar: at_least(lo, hi, bar, strict=True), "")
             for a, b in zip(pw, pw[1:], strict=False)]
    parts = parts or [_too_few_rows("PW Q(λ) across λ", "fewer than two PW Q(λ)")]
    return decide(2, statement, test, parts, CPU_FIGURES + ("fig2",), prefix=note)


def claim_fast_beats_pw(rows: Sequence[Row]) -> Claim:
    statement = "For the best λ = 0.95, Fast Q(λ) is more than four times faster than PW."
    test = ("PW Q(0.95) over Fast Q(0.95): geometric mean of the per-maze CPU ratios, 95% "
            f"bootstrap interval > {FAST_OVER_PW:g}")
    fast, pw = _row(rows, f"Fast Q({LAMBDA_BEST:g})"), _row(rows, f"PW Q({LAMBDA_BEST:g})")
    if fast is None or pw is None:
        return not_applicable(3, statement, test, "needs both Fast Q(0.95) and PW Q(0.95)",
                              CPU_FIGURES)
    part = cpu_ratio(f"{pw.system} / {fast.system}", pw, fast, FAST_OVER_PW,
                     lambda lo, hi, bar: at_least(lo, hi, bar, strict=True), "")
    return decide(3, statement, test, [part], CPU_FIGURES)


def claim_fast_cheap(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ) costs little more CPU time than Q-learning."
    test = ("every Fast Q(λ) over Q-learning: geometric mean of the per-maze CPU ratios, 95% "
            f"bootstrap interval ≤ {PAPER_FAST_OVER_Q:.2f} (the paper's Fast Q(0.95) / "
            "Q-learning, 610 s / 390 s: 'little more' = no more than the paper's own ratio)")
    q = _row(rows, "Q-learning")
    fast, present, note = _cpu_rows(rows, "fast")
    if q is None or not present:
        return not_applicable(4, statement, test, "needs Q-learning and at least one Fast "
                              "Q(λ)", CPU_FIGURES)
    parts = [cpu_ratio(f"{r.system} / Q-learning", r, q, PAPER_FAST_OVER_Q, at_most, "")
             for r in fast] or [_too_few_rows("Fast Q(λ) / Q-learning", "no Fast Q(λ)")]
    return decide(4, statement, test, parts, CPU_FIGURES, prefix=note)


# --- claims 5-7: learning -------------------------------------------------------------------


def claim_high_lambda_learns_more(rows: Sequence[Row]) -> Claim:
    statement = ("Larger λ learns much faster than small λ: Q(λ ≥ 0.9) far above Q-learning, "
                 "and Q(0.9), Q(0.95) above Q(0.5).")
    test = (f"every Q(λ ≥ {HIGH_LAMBDA:g}) row's mean total over Q-learning's (paired by maze "
            f"and seed, 95% bootstrap interval) ≥ {MUCH_FASTER:g}; and Q(λ) at λ ∈ "
            f"{{{', '.join(f'{x:g}' for x in ABOVE_SMALL)}}} over the same algorithm's "
            f"Q({SMALL_LAMBDA:g}) > 1 (λ = 0.99 against 0.5 reported: the paper's own 0.99 "
            "rows are below its 0.5 rows)")
    q = _row(rows, "Q-learning")
    high = [r for r in canonical(rows) if r.algorithm in ("fast", "pw")
            and r.lam >= HIGH_LAMBDA and _has(r, vocab.M_TOTAL)]
    high.sort(key=lambda r: (r.algorithm != "fast", r.lam))
    if not _has(q, vocab.M_TOTAL) or not high:
        return not_applicable(5, statement, test, f"needs Q-learning and a Q(λ ≥ "
                              f"{HIGH_LAMBDA:g})", PERF_FIGURES)
    parts = [total_ratio(f"{r.system} / Q-learning", r, q, MUCH_FASTER, False, "")
             for r in high]
    for r in high:
        small = next((s for s in canonical(rows) if s.algorithm == r.algorithm
                      and s.lam == SMALL_LAMBDA and _has(s, vocab.M_TOTAL)), None)
        if small is not None:
            decides = any(math.isclose(r.lam, x) for x in ABOVE_SMALL)
            parts.append(total_ratio(f"{r.system} / {small.system}", r, small, 1.0, True, "",
                                     decides))
    return decide(5, statement, test, parts, PERF_FIGURES)


def claim_fast_equals_pw(rows: Sequence[Row]) -> Claim:
    statement = "Fast Q(λ) and PW learn about equally well."
    test = (f"at every λ with both: TOST on the per-maze differences of total performance "
            f"(Fast − PW, paired by maze and seed): the 95% t interval inside ±"
            f"{EQUIVALENCE_MARGIN:.0%} of their mean total (each one-sided test at 2.5%)")
    parts = []
    for fast in _by_algorithm(rows, "fast"):
        pw = next((r for r in _by_algorithm(rows, "pw") if r.lam == fast.lam), None)
        if pw is None or not (_has(fast, vocab.M_TOTAL) and _has(pw, vocab.M_TOTAL)):
            continue
        parts.append(_equivalence(fast, pw))
    if not parts:
        return not_applicable(6, statement, test, "needs Fast and PW at a common λ",
                              PERF_FIGURES)
    return decide(6, statement, test, parts, PERF_FIGURES, "share",
                  "Fast − PW as a share of their mean total: ")


def _equivalence(fast: Row, pw: Row) -> Part:
    label = f"λ={fast.lam:g}"
    a, b = paired_by_maze(fast.paired(vocab.M_TOTAL), pw.paired(vocab.M_TOTAL))
    if a.size < MIN_MAZES:
        return too_few(label, a.size, f"{fast.system} and {pw.system}")
    scale = float(np.mean([a.mean(), b.mean()]))
    if not scale > 0:
        return Part(label, math.nan, math.nan, math.nan, INCONCLUSIVE, a.size,
                    "the mean total is not positive: no relative margin")
    d = (a - b) / scale  # the per-maze difference as a share of the mean total
    ci = t_interval(d)
    margin = EQUIVALENCE_MARGIN
    p_tost = max(t_pvalue(d, -margin, "greater"), t_pvalue(d, margin, "less"))
    if ci.low > -margin and ci.high < margin:
        verdict = PASS
    elif ci.low > margin or ci.high < -margin:
        verdict = FAIL
    else:
        verdict = INCONCLUSIVE
    slack = min(margin - ci.high, ci.low + margin)
    detail = f"TOST p = {p_tost:.2g}, margin ±{margin:.0%}"
    return Part(label, ci.mean, ci.low, ci.high, verdict, a.size, detail, slack=slack)


def claim_best_final(rows: Sequence[Row]) -> Claim:
    statement = "The final performance is best for Q-learning and Q(0.95)."
    test = (f"for each of {', '.join(BEST_SYSTEMS)} and every other row: the paired per-maze "
            f"difference of final performance (row − best). FAIL if some row is significantly "
            f"higher (one-sided paired t test and Wilcoxon signed-rank test both, each "
            f"Holm-corrected, α = {ALPHA:g}: finals are counted in goals, so the t test's "
            f"normality is not taken on trust); PASS if every difference's simultaneous "
            f"(Bonferroni) upper bound is ≤ {FINAL_MARGIN_SHARE:.1%} of the optimum (one goal in "
            "the final window)")
    figures = PERF_FIGURES
    best = [r for r in (_row(rows, s) for s in BEST_SYSTEMS) if _has(r, vocab.M_FINAL)]
    others = [r for r in canonical(rows) if _has(r, vocab.M_FINAL)]
    if not best or len(others) < 2:
        return not_applicable(7, statement, test, "needs one of the paper's best systems "
                              f"({', '.join(BEST_SYSTEMS)}) and another row", figures)
    parts: list[Part | None] = []
    tested = []  # (index in parts, label, differences, margin)
    for b in best:
        for x in others:
            if x is b:
                continue
            label = f"{x.system} − {b.system}"
            xs, bs = paired_by_maze(x.paired(vocab.M_FINAL), b.paired(vocab.M_FINAL))
            if xs.size < MIN_MAZES:
                parts.append(too_few(label, xs.size, f"{x.system} and {b.system}"))
                continue
            optimum = b.paired(vocab.M_OPTIMUM)
            scale = float(np.mean(list(optimum.values()))) if optimum else float(bs.mean())
            tested.append((len(parts), label, xs - bs, FINAL_MARGIN_SHARE * abs(scale)))
            parts.append(None)
    m = len(tested)
    t_adjusted = holm([t_pvalue(d, 0.0, "greater") for _, _, d, _ in tested])
    rank_adjusted = holm([signed_rank_pvalue(d, "greater") for _, _, d, _ in tested])
    for (index, label, d, margin), p, p_rank in zip(tested, t_adjusted, rank_adjusted,
                                                    strict=True):
        ci = t_interval(d)
        upper = t_interval(d, 1 - ALPHA / m, "less").high  # simultaneous one-sided bound
        higher = p < ALPHA and p_rank < ALPHA
        verdict = FAIL if higher else PASS if upper <= margin else INCONCLUSIVE
        parts[index] = Part(label, ci.mean, ci.low, ci.high, verdict, d.size,
                            f"Holm p = {p:.2g} (t), {p_rank:.2g} (signed rank); bound "
                            f"{_DIFF(upper)} vs margin {format_quantity(margin)}",
                            slack=margin - upper)
    shares = [f"{b.system} {b.final.mean / b.optimum.mean:.1%} of the optimum" for b in best
              if b.optimum.mean > 0]
    worst_first = sorted(parts, key=lambda p: -p.statistic if math.isfinite(p.statistic)
                         else math.inf)
    return decide(7, statement, test, worst_first, figures, "difference",
                  "; ".join(shares) + ". " if shares else "")


CHECKS = (claim_fast_flat, claim_pw_grows, claim_fast_beats_pw, claim_fast_cheap,
          claim_high_lambda_learns_more, claim_fast_equals_pw, claim_best_final)


def check_claims(rows: Sequence[Row]) -> list[Claim]:
    """All seven claims, in the paper's order."""
    return [check(rows) for check in CHECKS]


def as_record(claim: Claim) -> dict:
    """A claim as plain JSON-able data (NaN and infinities as None)."""
    record = json_safe(asdict(claim))
    record["interval"] = claim.headline
    return record
