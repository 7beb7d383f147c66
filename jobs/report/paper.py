"""The paper's Table 1 (Wiering & Schmidhuber, ECML'98) as reconstructed in NOTES.md.

The numbers live in ``jobs/data/table1.csv`` (a copy of ``shared/paper/table1.csv``) so a
report can be built anywhere the package is installed. Every cell keeps its uncertainty
mark: ``~`` = a lost digit could be 0 or 1 (off by 1.0K in the mean or std), ``≈`` = the
time column's best reading, ``?`` = the cell was lost entirely.
"""

from __future__ import annotations

import csv
import functools
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from types import MappingProxyType

MARK_UNSURE = "~"  # a lost digit could be 0 or 1
MARK_READING = "≈"  # the CPU-time column: a best reading of a garbled number
MARK_LOST = "?"  # nothing of the cell survived

LEGEND = (
    "Paper: Wiering & Schmidhuber (ECML'98), Table 1, reconstructed (shared/paper/NOTES.md). "
    f"{MARK_UNSURE} = a lost digit could be 0 or 1 (mean or std may be off by 1.0K); "
    f"{MARK_READING} = best reading of the CPU time (SPARCstation seconds); "
    f"{MARK_LOST} = lost in the text."
)


@dataclass(frozen=True)
class PaperCell:
    """One mean ± std of the paper, or a lost cell (mean is NaN)."""

    mean: float
    std: float
    certain: bool

    @property
    def lost(self) -> bool:
        return math.isnan(self.mean)


@dataclass(frozen=True)
class PaperRow:
    system: str
    algorithm: str
    lam: float
    beta: float
    final: PaperCell
    total: PaperCell
    time: PaperCell


def _number(text: str) -> float:
    return float(text) if text.strip() else math.nan


def _cell(row: dict[str, str], prefix: str) -> PaperCell:
    mean = _number(row[f"{prefix}_mean"])
    certain = row[f"{prefix}_certain"].strip() == "1"
    return PaperCell(mean, _number(row[f"{prefix}_std"]), certain)


def parse_table(text: str) -> list[PaperRow]:
    """Parse the CSV format of ``data/table1.csv`` (``#`` lines are comments)."""
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith("#")]
    rows = []
    for row in csv.DictReader(io.StringIO("\n".join(lines))):
        rows.append(PaperRow(
            system=row["system"], algorithm=row["algorithm"],
            lam=float(row["lambda"]), beta=float(row["beta"]),
            final=_cell(row, "final"), total=_cell(row, "total"), time=_cell(row, "time"),
        ))
    return rows


@functools.cache
def load_table() -> Mapping[str, PaperRow]:
    """The paper's rows keyed by system name ("Q-learning", "Fast Q(0.95)", ...); read once,
    read-only."""
    text = resources.files("jobs").joinpath("data/table1.csv").read_text(encoding="utf-8")
    return MappingProxyType({row.system: row for row in parse_table(text)})


def format_cell(cell: PaperCell, kind: str) -> str:
    """The paper's cell as printed: ``41.5K ± 0.5K``, ``~41.2K ± 0.7K``, ``≈ 610 ± 32``, ``?``.

    ``kind`` is "final" (thousands), "total" (millions) or "time" (seconds).
    """
    if cell.lost:
        return MARK_LOST
    if kind == "final":
        body = f"{cell.mean / 1e3:.1f}K ± {cell.std / 1e3:.1f}K"
    elif kind == "total":
        body = f"{cell.mean / 1e6:.1f}M ± {cell.std / 1e6:.1f}M"
    else:
        body = f"{cell.mean:.0f} ± {cell.std:.0f}"
    if cell.certain:
        return body
    return f"{MARK_READING} {body}" if kind == "time" else f"{MARK_UNSURE}{body}"


def time_ratio_to_q(rows: dict[str, PaperRow], system: str) -> float:
    """The paper's CPU time of ``system`` over Q-learning's (NaN where a cell was lost)."""
    row, q = rows.get(system), rows.get("Q-learning")
    if row is None or q is None or row.time.lost or q.time.lost:
        return math.nan
    return row.time.mean / q.time.mean
