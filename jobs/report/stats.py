"""Aggregation of tracked runs into Table 1 rows and mean curves, and the intervals and paired
comparisons the claims rest on. Pure: numbers in, numbers out.

A record is anything with ``row`` (its Table 1 row), ``system`` (the paper's name),
``algorithm``, ``lam``, ``beta``, ``maze_index``, ``seed``,
``metrics`` (name -> float) and ``curves`` (name -> (steps, values)), and optionally
``timed_here`` (False: its CPU time was measured by another code version or on another host,
so it is kept out of every CPU figure); ``jobs.report.results.Point`` is one. The mean and std are
over every included run of a system, i.e. over mazes and seeds; std is the sample std
(ddof=1), as "mean ± std over the 20 mazes" in the paper.

Intervals: the maze is the unit. Runs are paired by (maze, seed) (the same maze and the same
exploration seed), a maze's runs over seeds are averaged, and a 95% interval comes from a
bootstrap that resamples mazes (``scipy.stats.bootstrap``, BCa, a fixed seed so a report is
reproducible), jointly for paired rows. This is the bootstrap stratified by maze for the
data this sweep has: with one seed a maze, resampling runs within a maze would have nothing
to resample, so the mazes are resampled and a maze's seeds stay together.
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats as scipy_stats

from jobs import vocab
from qlambda.learners import REGISTRY

ALGORITHM_ORDER = {name: entry.order for name, entry in REGISTRY.items()}

CONFIDENCE = 0.95  # every interval shown (Table 1's cells, the claims, the nightly)
N_RESAMPLES = 9_999  # bootstrap resamples: the 2.5% and 97.5% quantiles from ~250 each
BOOTSTRAP_SEED = 1998  # fixed: the same runs give the same intervals in every report
MIN_MAZES = 5  # fewer mazes: no interval, and every claim on them INCONCLUSIVE. A t interval
# of 4 mazes is ±3.2 standard errors wide, a bootstrap of 4 values has 35 distinct resamples.
NAN_INTERVAL = (math.nan, math.nan)
# scipy >= 1.15 seeds bootstrap with rng=, older releases (pyproject allows 1.11) random_state=
_SEED_KEYWORD = "rng" if "rng" in inspect.signature(scipy_stats.bootstrap).parameters \
    else "random_state"
SAMPLED = (vocab.M_FINAL, vocab.M_TOTAL, vocab.M_CPU, vocab.M_OPTIMUM)  # kept per run


@dataclass(frozen=True)
class Stat:
    """Mean, sample std and count of one metric over runs (std is NaN for n < 2), and the
    95% bootstrap interval of the mean over mazes (``low``, ``high``; NaN with fewer than
    two mazes)."""

    mean: float
    std: float
    n: int
    low: float = math.nan
    high: float = math.nan

    @classmethod
    def of(cls, values: Iterable[float]) -> Stat:
        array = np.asarray([v for v in values if v is not None and not math.isnan(v)], float)
        if array.size == 0:
            return cls(math.nan, math.nan, 0)
        std = float(array.std(ddof=1)) if array.size > 1 else math.nan
        return cls(float(array.mean()), std, int(array.size))


@dataclass(frozen=True)
class Row:
    """One line of Table 1: a system (with the settings that tell it from other rows)."""

    system: str  # the row's label: "Fast Q(0.9)", or "Fast Q(0.9), β=0.2" in a λ × β grid
    base_system: str  # the paper's name: "Fast Q(0.9)"
    algorithm: str
    lam: float
    beta: float
    n_runs: int
    n_mazes: int
    n_seeds: int
    final: Stat
    total: Stat
    cpu: Stat
    optimum: Stat
    updates_per_step: Stat
    # per metric of SAMPLED, each run's value as (maze, seed, value): what the paired
    # comparisons need (the CPU time only of runs timed here)
    samples: Mapping[str, tuple[tuple[int, int, float], ...]] = field(default_factory=dict)

    def paired(self, metric: str) -> dict[tuple[int, int], float]:
        """(maze, seed) -> this row's value of ``metric`` (the mean, should a row have two
        runs of one maze and seed)."""
        return keyed(self.samples.get(metric, ()))


def system_sort_key(algorithm: str, lam: float, system: str) -> tuple:
    """The paper's row order: Q-learning, then Fast Q(λ) by λ, then PW Q(λ) by λ."""
    rank = 0 if system == "Q-learning" else ALGORITHM_ORDER.get(algorithm, len(ALGORITHM_ORDER))
    return (rank, lam, system)


def table_rows(records: Sequence) -> list[Row]:
    """One Row per row label present in ``records``, in the paper's order."""
    by_row: dict[str, list] = defaultdict(list)
    for record in records:
        by_row[record.row].append(record)
    rows = []
    for label, group in by_row.items():
        first = group[0]
        algorithm = "q" if first.system == "Q-learning" else first.algorithm
        samples = {metric: _samples(group, metric) for metric in SAMPLED}
        stat = {metric: with_interval(Stat.of(v for _, _, v in samples[metric]),
                                      samples[metric]) for metric in SAMPLED}
        rows.append(Row(
            system=label, base_system=first.system, algorithm=algorithm,
            lam=0.0 if algorithm == "q" else first.lam, beta=first.beta,
            n_runs=len(group),
            n_mazes=len({r.maze_index for r in group}),
            n_seeds=len({r.seed for r in group}),
            final=stat[vocab.M_FINAL], total=stat[vocab.M_TOTAL], cpu=stat[vocab.M_CPU],
            optimum=stat[vocab.M_OPTIMUM],
            updates_per_step=Stat.of(r.metrics.get(vocab.M_UPDATES_PER_STEP) for r in group),
            samples=samples,
        ))
    return sorted(rows, key=lambda row: system_sort_key(row.algorithm, row.lam, row.system))


def _samples(group: Sequence, metric: str) -> tuple[tuple[int, int, float], ...]:
    """(maze, seed, value) of each run with a finite value; CPU time only of runs timed by
    this sweep's code on its host (``timed_here``)."""
    out = []
    for record in group:
        value = record.metrics.get(metric)
        if value is None or not math.isfinite(value):
            continue
        if metric == vocab.M_CPU and not getattr(record, "timed_here", True):
            continue
        out.append((int(record.maze_index), int(record.seed), float(value)))
    return tuple(out)


# --- pairing and intervals ---------------------------------------------------------------


def keyed(samples: Iterable[tuple[int, int, float]]) -> dict[tuple[int, int], float]:
    """(maze, seed) -> value (duplicates of a key averaged)."""
    grouped: dict[tuple[int, int], list[float]] = defaultdict(list)
    for maze, seed, value in samples:
        grouped[(maze, seed)].append(value)
    return {key: float(np.mean(values)) for key, values in grouped.items()}


def maze_means(samples: Iterable[tuple[int, int, float]]) -> np.ndarray:
    """One value per maze: the mean over its seeds (the unit every interval resamples)."""
    by_maze: dict[int, list[float]] = defaultdict(list)
    for (maze, _), value in keyed(samples).items():
        by_maze[maze].append(value)
    return np.array([np.mean(by_maze[m]) for m in sorted(by_maze)], dtype=float)


def paired_by_maze(*samples: Mapping[tuple[int, int], float],
                   transform: Callable[[float], float] | None = None) -> list[np.ndarray]:
    """Paired values, one array per sample over the same mazes: the (maze, seed) keys every
    sample has (with a finite value, after ``transform``), averaged over seeds per maze."""
    values = [{k: (transform(v) if transform else v) for k, v in s.items()} for s in samples]
    common = set.intersection(*(set(k for k, v in s.items() if math.isfinite(v))
                                for s in values)) if values else set()
    mazes = sorted({maze for maze, _ in common})
    return [np.array([np.mean([s[k] for k in common if k[0] == maze]) for maze in mazes],
                     dtype=float) for s in values]


def log_or_nan(value: float) -> float:
    return math.log(value) if value > 0 else math.nan


def bootstrap_interval(arrays: Sequence[np.ndarray], statistic: Callable,
                       level: float = CONFIDENCE) -> tuple[float, float]:
    """The ``level`` BCa bootstrap interval of ``statistic(*arrays, axis=-1)``, the arrays
    resampled jointly (paired: they are indexed by the same mazes). NaN with fewer than
    MIN_MAZES mazes; [x, x] when every resample gives the same x (constant data)."""
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    if not arrays or arrays[0].size < MIN_MAZES or any(not np.isfinite(a).all()
                                                        for a in arrays):
        return NAN_INTERVAL
    if all(np.ptp(a) == 0 for a in arrays):
        value = float(statistic(*arrays, axis=-1))
        return value, value
    for method in ("BCa", "percentile"):  # BCa is undefined for some skewed samples
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # degenerate-data and BCa warnings: checked below
            result = scipy_stats.bootstrap(
                arrays, statistic, n_resamples=N_RESAMPLES, vectorized=True, paired=True,
                axis=-1, confidence_level=level, method=method,
                **{_SEED_KEYWORD: np.random.default_rng(BOOTSTRAP_SEED)})
        low, high = (float(x) for x in result.confidence_interval)
        if math.isfinite(low) and math.isfinite(high):
            return low, high
    return NAN_INTERVAL


def _mean(x, axis=-1):
    return np.mean(x, axis=axis)


def mean_interval(values: np.ndarray, level: float = CONFIDENCE) -> tuple[float, float]:
    """The bootstrap interval of the mean of one value per maze."""
    return bootstrap_interval([values], _mean, level)


def with_interval(stat: Stat, samples: Iterable[tuple[int, int, float]]) -> Stat:
    """``stat`` with the 95% bootstrap interval of the mean over mazes."""
    low, high = mean_interval(maze_means(samples))
    return replace(stat, low=low, high=high)


@dataclass(frozen=True)
class Ratio:
    """A paired ratio of two rows over the mazes both have, with its 95% interval."""

    value: float
    low: float
    high: float
    n: int  # mazes paired

    @classmethod
    def none(cls, n: int = 0) -> Ratio:
        return cls(math.nan, math.nan, math.nan, n)


def geometric_ratio(num: Mapping[tuple[int, int], float],
                    den: Mapping[tuple[int, int], float]) -> Ratio:
    """The geometric mean over mazes of the per-maze ratio num / den (runs paired by maze and
    seed), with the bootstrap interval: for CPU times, where a slow maze slows every system
    on it and the ratio, not the seconds, is what carries over between machines."""
    a, b = paired_by_maze(num, den, transform=log_or_nan)
    if a.size == 0:
        return Ratio.none()
    d = a - b  # per-maze log ratios: their mean is the log of the geometric-mean ratio
    low, high = mean_interval(d)
    return Ratio(math.exp(float(d.mean())), math.exp(low), math.exp(high), int(d.size))


def _ratio_of_means(x, y, axis=-1):
    return np.mean(x, axis=axis) / np.mean(y, axis=axis)


def ratio_of_means(num: Mapping[tuple[int, int], float],
                   den: Mapping[tuple[int, int], float]) -> Ratio:
    """num's mean over den's on the mazes both have (paired by maze and seed), with the
    bootstrap interval (mazes resampled jointly); NaN if den's mean is not positive."""
    a, b = paired_by_maze(num, den)
    if a.size == 0 or not b.mean() > 0:
        return Ratio.none(int(a.size))
    low, high = bootstrap_interval([a, b], _ratio_of_means)
    return Ratio(float(a.mean() / b.mean()), low, high, int(a.size))


@dataclass(frozen=True)
class TInterval:
    """The mean of paired differences and its t interval (one-sided: one end infinite); n, the
    mazes; constant differences give a zero-width interval."""

    mean: float
    low: float
    high: float
    n: int


def t_interval(d: np.ndarray, level: float = CONFIDENCE,
               alternative: str = "two-sided") -> TInterval:
    """``scipy.stats.ttest_1samp``'s interval of the mean of ``d`` (NaN for n < 2)."""
    d = np.asarray(d, dtype=float)
    if d.size < 2:
        return TInterval(float(d.mean()) if d.size else math.nan, math.nan, math.nan, d.size)
    mean = float(d.mean())
    if _constant(d):
        low = -math.inf if alternative == "less" else mean
        high = math.inf if alternative == "greater" else mean
        return TInterval(mean, low, high, d.size)
    ci = scipy_stats.ttest_1samp(d, 0.0, alternative=alternative).confidence_interval(level)
    return TInterval(mean, float(ci.low), float(ci.high), d.size)


def t_pvalue(d: np.ndarray, popmean: float, alternative: str) -> float:
    """One-sample t test of ``d`` against ``popmean`` (``scipy.stats.ttest_1samp``);
    constant ``d``: 0 if it lies on the alternative's side, else 1."""
    d = np.asarray(d, dtype=float)
    if d.size < 2:
        return math.nan
    if _constant(d):
        above = d[0] > popmean
        below = d[0] < popmean
        hit = {"greater": above, "less": below, "two-sided": above or below}[alternative]
        return 0.0 if hit else 1.0
    return float(scipy_stats.ttest_1samp(d, popmean, alternative=alternative).pvalue)


def signed_rank_pvalue(d: np.ndarray, alternative: str) -> float:
    """Wilcoxon's signed-rank test of paired differences ``d`` against 0
    (``scipy.stats.wilcoxon``, zeros dropped); 1 when every difference is 0."""
    d = np.asarray(d, dtype=float)
    if d.size < 2:
        return math.nan
    if not np.any(d):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # few non-zero differences: its normal approximation
        return float(scipy_stats.wilcoxon(d, alternative=alternative).pvalue)


def _constant(d: np.ndarray) -> bool:
    """Equal to rounding (a t statistic of rounding noise is meaningless)."""
    return bool(np.ptp(d) <= 1e-12 * np.abs(d).max())


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment (family-wise error rate) of ``pvalues``, in their order."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    adjusted = [math.nan] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class MeanCurve:
    """A curve averaged over runs at the steps every run has."""

    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    n: int


def mean_curve(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> MeanCurve | None:
    """Average curves over runs at the steps common to all of them (None if none are)."""
    curves = [(np.asarray(s), np.asarray(v, float)) for s, v in curves if len(s)]
    if not curves:
        return None
    common = curves[0][0]
    for steps, _ in curves[1:]:
        common = np.intersect1d(common, steps)
    if common.size == 0:
        return None
    stacked = np.vstack([v[np.searchsorted(s, common)] for s, v in _sorted(curves)])
    std = stacked.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(common.size)
    return MeanCurve(common, stacked.mean(axis=0), std, len(curves))


def _sorted(curves):
    for steps, values in curves:
        order = np.argsort(steps, kind="stable")
        yield steps[order], values[order]


def curves_by_system(records: Sequence, curve: str) -> dict[str, MeanCurve]:
    """The mean curve ``curve`` of every row that has it, keyed by row label."""
    grouped: dict[str, list] = defaultdict(list)
    for record in records:
        if curve in record.curves:
            grouped[record.row].append(record.curves[curve])
    out = {}
    for system, group in grouped.items():
        averaged = mean_curve(group)
        if averaged is not None:
            out[system] = averaged
    return out
