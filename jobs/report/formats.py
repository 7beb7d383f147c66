"""How the report shows what it found: numbers on the table's scale, Table 1's cells, the
claims' verdicts and statistics, and the captions of its figures' words. No statistics are
computed here and nothing of the report is imported (jobs.report.paper's cells aside), so every
module of the report, the HTML page included, may use it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from jobs.report import paper


def json_safe(value):
    """Plain data with NaN and infinities as None (JSON has neither), through mappings,
    lists and tuples."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value

if TYPE_CHECKING:  # the types of a table line's numbers (jobs.report.stats makes them)
    from jobs.report.stats import Ratio, Row, Stat

# --- numbers -----------------------------------------------------------------------------
DASH = "–"


def _scale(value: float) -> tuple[float, str]:
    magnitude = abs(value)
    if magnitude >= 1e6:
        return 1e6, "M"
    if magnitude >= 1e3:
        return 1e3, "K"
    return 1.0, ""


def format_quantity(value: float) -> str:
    """``9.34M``, ``41.60K``, ``-2.16M``, ``512.00``: a reward on the table's scale."""
    if math.isnan(value):
        return DASH
    factor, unit = _scale(value)
    return f"{value / factor:.2f}{unit}"


def format_stat(stat: Stat, kind: str = "perf", interval: bool = True) -> str:
    """``41.60K ± 0.50K [41.38K, 41.82K]``, ``4.90M ± 0.27M [4.78M, 5.02M]``: mean ± sample
    std, then the 95% interval of the mean (where there is one); CPU time as ``0.512 s ±
    0.031 s`` or, under a second, ``77.2 ms ± 6.3 ms``."""
    if stat.n == 0 or math.isnan(stat.mean):
        return DASH
    if kind == "cpu":
        factor, unit = (1.0, " s") if abs(stat.mean) >= 1 else (1e-3, " ms")
        mean = stat.mean / factor
        digits = max(0, 2 - math.floor(math.log10(abs(mean)))) if mean else 2  # 3 significant

        def show(x: float) -> str:
            return f"{x / factor:.{digits}f}{unit}"
    else:
        factor, unit = _scale(stat.mean)

        def show(x: float) -> str:
            return f"{x / factor:.2f}{unit}"
    body = show(stat.mean) if math.isnan(stat.std) else f"{show(stat.mean)} ± {show(stat.std)}"
    if interval and not (math.isnan(stat.low) or math.isnan(stat.high)):
        body += f" [{show(stat.low)}, {show(stat.high)}]"
    return body


def _ratio(x: float) -> str:
    return DASH if math.isnan(x) else f"{x:.2f}"


def format_ratio(ratio: Ratio | None) -> str:
    """``1.77 [1.65, 1.90]``, the value alone where there is no interval, or a dash."""
    if ratio is None or math.isnan(ratio.value):
        return DASH
    if math.isnan(ratio.low) or math.isnan(ratio.high):
        return _ratio(ratio.value)
    return f"{ratio.value:.2f} [{ratio.low:.2f}, {ratio.high:.2f}]"



# --- Table 1's lines and cells -------------------------------------------------------------
@dataclass(frozen=True)
class TableLine:
    """One row of Table 1 with the paper's row beside it (None where the paper has none)."""

    row: Row
    paper: paper.PaperRow | None
    cpu_ratio_q: Ratio  # our CPU time over Q-learning's, paired by maze and seed
    paper_cpu_ratio_q: float
    fast_over_pw_total: Ratio | None = None  # a Fast row: its total over PW's at its λ, β
    pw_over_fast_cpu: Ratio | None = None  # a PW row: its CPU time over Fast's at its λ, β


HEADERS = ("System", "Runs", "Final (ours)", "Final (paper)", "Total (ours)", "Total (paper)",
           "CPU time (ours)", "CPU s (paper)", "CPU/Q (ours)", "CPU/Q (paper)",
           "Fast/PW total (ours)", "PW/Fast CPU (ours)")


def display_cells(line: TableLine) -> list[str]:
    row, theirs = line.row, line.paper
    return [
        row.system, str(row.n_runs),
        format_stat(row.final), paper.format_cell(theirs.final, "final") if theirs else DASH,
        format_stat(row.total), paper.format_cell(theirs.total, "total") if theirs else DASH,
        format_stat(row.cpu, "cpu"), paper.format_cell(theirs.time, "time") if theirs else DASH,
        format_ratio(line.cpu_ratio_q), _ratio(line.paper_cpu_ratio_q),
        format_ratio(line.fast_over_pw_total), format_ratio(line.pw_over_fast_cpu),
    ]



# --- the claims' verdicts -------------------------------------------------------------------
PASS, FAIL, INCONCLUSIVE, NA = "PASS", "FAIL", "INCONCLUSIVE", "N/A"
VERDICTS = (PASS, FAIL, INCONCLUSIVE, NA)


@dataclass(frozen=True)
class Part:
    """One comparison inside a claim: its statistic, the 95% interval, and its verdict."""

    label: str  # "Fast Q(0.9) / Q-learning"
    statistic: float
    low: float
    high: float
    verdict: str
    n_mazes: int
    detail: str = ""  # the bar, p-values, or why there is no test
    decides: bool = True  # False: reported beside the claim, not part of its verdict
    slack: float = math.nan  # how far the interval is from the bar, on the claim's side


@dataclass(frozen=True)
class Claim:
    number: int
    statement: str  # the paper's claim in its words
    test: str  # what we check
    verdict: str  # PASS, FAIL, INCONCLUSIVE or N/A
    evidence: str  # the numbers behind the verdict, or why it is N/A / INCONCLUSIVE
    figures: tuple[str, ...] = field(default=())  # names of the report's figures to look at
    statistic: float = math.nan  # the deciding part's statistic and 95% interval
    low: float = math.nan
    high: float = math.nan
    parts: tuple[Part, ...] = ()
    kind: str = "ratio"  # what the statistic is: a "ratio", a "difference" or a "share"
    context: str = ""  # what the evidence says before its comparisons

    @property
    def failed(self) -> bool:
        return self.verdict == FAIL

    @property
    def headline(self) -> str:
        """``1.21 [1.15, 1.30]``: the deciding statistic and its interval ("–": none)."""
        if math.isnan(self.statistic):
            return "–"
        return interval_text(self.statistic, self.low, self.high, FORMATS[self.kind])


# --- formatting -------------------------------------------------------------------------


def _RATIO(x: float) -> str:  # noqa: N802 - a formatter, named like a constant
    return "–" if math.isnan(x) else f"{x:.2f}"


def _DIFF(x: float) -> str:  # noqa: N802
    if math.isnan(x):
        return "–"
    if abs(x) < 1e3:
        return f"{x:+.0f}".replace("-0", "0").replace("+0", "0")
    return ("+" if x > 0 else "") + format_quantity(x)


def _PERCENT(x: float) -> str:  # noqa: N802
    return "–" if math.isnan(x) else f"{x:+.1%}"


FORMATS = {"ratio": _RATIO, "difference": _DIFF, "share": _PERCENT}


def interval_text(statistic: float, low: float, high: float, fmt: Callable = _RATIO) -> str:
    if math.isnan(low) or math.isnan(high):
        return fmt(statistic)
    return f"{fmt(statistic)} [{fmt(low)}, {fmt(high)}]"


def summary(claims: Sequence[Claim]) -> str:
    """``3 PASS, 1 FAIL, 2 INCONCLUSIVE, 1 N/A``."""
    counts = {v: sum(c.verdict == v for c in claims) for v in VERDICTS}
    return ", ".join(f"{n} {v}" for v, n in counts.items())


