"""Aggregation of tracked runs into Table 1 rows and mean curves. Pure: numbers in, numbers out.

A record is anything with ``row`` (its Table 1 row), ``system`` (the paper's name),
``algorithm``, ``lam``, ``beta``, ``maze_index``, ``seed``,
``metrics`` (name -> float) and ``curves`` (name -> (steps, values)); ``jobs.results.Point``
is one. The mean and std are over every included run of a system, i.e. over mazes and
seeds; std is the sample std (ddof=1), as "mean ± std over the 20 mazes" in the paper.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from jobs import schema
from qlambda.learners import REGISTRY

ALGORITHM_ORDER = {name: entry.order for name, entry in REGISTRY.items()}


@dataclass(frozen=True)
class Stat:
    """Mean, sample std and count of one metric over runs (std is NaN for n < 2)."""

    mean: float
    std: float
    n: int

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
        rows.append(Row(
            system=label, base_system=first.system, algorithm=algorithm,
            lam=0.0 if algorithm == "q" else first.lam, beta=first.beta,
            n_runs=len(group),
            n_mazes=len({r.maze_index for r in group}),
            n_seeds=len({r.seed for r in group}),
            final=Stat.of(r.metrics.get(schema.M_FINAL) for r in group),
            total=Stat.of(r.metrics.get(schema.M_TOTAL) for r in group),
            cpu=Stat.of(r.metrics.get(schema.M_CPU) for r in group),
            optimum=Stat.of(r.metrics.get(schema.M_OPTIMUM) for r in group),
            updates_per_step=Stat.of(r.metrics.get(schema.M_UPDATES_PER_STEP) for r in group),
        ))
    return sorted(rows, key=lambda row: system_sort_key(row.algorithm, row.lam, row.system))


def pooled_std(a: Stat, b: Stat) -> float:
    """The pooled sample std of two groups (NaN when there are fewer than 3 runs in all)."""
    dof = a.n + b.n - 2
    if a.n < 1 or b.n < 1 or dof < 1:
        return math.nan
    var = ((a.n - 1) * _zero_if_nan(a.std) ** 2 + (b.n - 1) * _zero_if_nan(b.std) ** 2) / dof
    return math.sqrt(var)


def _zero_if_nan(x: float) -> float:
    return 0.0 if math.isnan(x) else x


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
