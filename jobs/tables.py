"""Table 1 as text: ours beside the paper's, as Markdown, CSV, LaTeX and plain columns.

Our cells are mean ± sample std over the runs of a row (mazes × seeds); the paper's keep
their uncertainty marks (``jobs.paper``). The header says which sweep the table comes from
and, for a partial sweep, that it is partial and what was left out.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

from jobs import paper
from jobs.stats import Row, Stat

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


def format_stat(stat: Stat, kind: str = "perf") -> str:
    """``41.60K ± 0.50K``, ``4.90M ± 0.27M``; CPU time as ``0.512 s ± 0.031 s`` or, under a
    second, ``77.2 ms ± 6.3 ms``."""
    if stat.n == 0 or math.isnan(stat.mean):
        return DASH
    if kind == "cpu":
        factor, unit = (1.0, " s") if abs(stat.mean) >= 1 else (1e-3, " ms")
        mean = stat.mean / factor
        digits = max(0, 2 - math.floor(math.log10(abs(mean)))) if mean else 2  # 3 significant
        body = f"{mean:.{digits}f}{unit}"
        spread = f"{stat.std / factor:.{digits}f}{unit}"
    else:
        factor, unit = _scale(stat.mean)
        body = f"{stat.mean / factor:.2f}{unit}"
        spread = f"{stat.std / factor:.2f}{unit}"
    return body if math.isnan(stat.std) else f"{body} ± {spread}"


def _ratio(x: float) -> str:
    return DASH if math.isnan(x) else f"{x:.2f}"


@dataclass(frozen=True)
class TableLine:
    """One row of Table 1 with the paper's row beside it (None where the paper has none)."""

    row: Row
    paper: paper.PaperRow | None
    cpu_ratio_q: float  # our CPU time over Q-learning's
    paper_cpu_ratio_q: float


def table_lines(rows: Sequence[Row]) -> list[TableLine]:
    """Pair each row with the paper's row of the same system, when the paper ran it with the
    same β (a row of another β is not the paper's experiment)."""
    table = paper.load_table()
    q = next((r for r in rows if r.base_system == "Q-learning"), None)
    lines = []
    for row in rows:
        theirs = table.get(row.base_system)
        if theirs is not None and not math.isclose(theirs.beta, row.beta, abs_tol=1e-12):
            theirs = None
        ratio = row.cpu.mean / q.cpu.mean if q is not None and q.cpu.mean > 0 else math.nan
        paper_ratio = paper.time_ratio_to_q(table, row.base_system) if theirs else math.nan
        lines.append(TableLine(row, theirs, ratio, paper_ratio))
    return lines


HEADERS = ("System", "Runs", "Final (ours)", "Final (paper)", "Total (ours)", "Total (paper)",
           "CPU time (ours)", "CPU s (paper)", "CPU/Q (ours)", "CPU/Q (paper)")


def display_cells(line: TableLine) -> list[str]:
    row, theirs = line.row, line.paper
    return [
        row.system, str(row.n_runs),
        format_stat(row.final), paper.format_cell(theirs.final, "final") if theirs else DASH,
        format_stat(row.total), paper.format_cell(theirs.total, "total") if theirs else DASH,
        format_stat(row.cpu, "cpu"), paper.format_cell(theirs.time, "time") if theirs else DASH,
        _ratio(line.cpu_ratio_q), _ratio(line.paper_cpu_ratio_q),
    ]


def markdown(lines: Sequence[TableLine], notes: Sequence[str] = ()) -> str:
    """A GitHub-flavoured Markdown table, notes above it, the paper's legend below."""
    body = [list(HEADERS), ["---"] + ["---:"] * (len(HEADERS) - 1)]
    body += [display_cells(line) for line in lines]
    table = "\n".join("| " + " | ".join(cells) + " |" for cells in body)
    head = "\n\n".join(notes)
    return (head + "\n\n" if head else "") + table + "\n\n" + paper.LEGEND + "\n"


def plain(lines: Sequence[TableLine]) -> str:
    """Aligned columns for the terminal."""
    body = [list(HEADERS)] + [display_cells(line) for line in lines]
    widths = [max(len(cells[i]) for cells in body) for i in range(len(HEADERS))]
    out = []
    for n, cells in enumerate(body):
        out.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                             for i, (c, w) in enumerate(zip(cells, widths, strict=True))))
        if n == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


CSV_COLUMNS = (
    "system", "base_system", "algorithm", "lambda", "beta", "n_runs", "n_mazes", "n_seeds",
    "final_mean", "final_std", "total_mean", "total_std", "cpu_mean", "cpu_std", "cpu_ratio_q",
    "optimum_mean", "updates_per_step_mean",
    "paper_final_mean", "paper_final_std", "paper_final_certain",
    "paper_total_mean", "paper_total_std", "paper_total_certain",
    "paper_time_mean", "paper_time_std", "paper_time_certain", "paper_cpu_ratio_q",
)


def _num(x: float) -> float | str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else x


def records(lines: Sequence[TableLine]) -> list[dict]:
    """One plain dict per row, with the CSV columns (empty string = no value)."""
    out = []
    for line in lines:
        row, theirs = line.row, line.paper
        record = {
            "system": row.system, "base_system": row.base_system, "algorithm": row.algorithm,
            "lambda": row.lam, "beta": row.beta, "n_runs": row.n_runs,
            "n_mazes": row.n_mazes, "n_seeds": row.n_seeds,
            "final_mean": row.final.mean, "final_std": row.final.std,
            "total_mean": row.total.mean, "total_std": row.total.std,
            "cpu_mean": row.cpu.mean, "cpu_std": row.cpu.std, "cpu_ratio_q": line.cpu_ratio_q,
            "optimum_mean": row.optimum.mean,
            "updates_per_step_mean": row.updates_per_step.mean,
            "paper_cpu_ratio_q": line.paper_cpu_ratio_q,
        }
        for kind in ("final", "total", "time"):
            cell = getattr(theirs, kind) if theirs else None
            record[f"paper_{kind}_mean"] = cell.mean if cell else math.nan
            record[f"paper_{kind}_std"] = cell.std if cell else math.nan
            record[f"paper_{kind}_certain"] = int(cell.certain) if cell and not cell.lost else ""
        out.append({k: _num(record[k]) for k in CSV_COLUMNS})
    return out


def to_csv(lines: Sequence[TableLine], notes: Sequence[str] = ()) -> str:
    """CSV with ``#`` comment lines on top (like data/table1.csv): the notes."""
    buffer = io.StringIO()
    for note in notes:
        for part in note.splitlines():
            buffer.write(f"# {part}\n")
    writer = csv.DictWriter(buffer, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(records(lines))
    return buffer.getvalue()


LATEX_SYMBOLS = (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("#", r"\#"),
                 ("_", r"\_"), ("±", r"$\pm$"), ("≈", r"$\approx$"), ("~", r"$\sim$"),
                 ("λ", r"$\lambda$"), ("β", r"$\beta$"), ("γ", r"$\gamma$"), ("ε", r"$\epsilon$"),
                 ("α", r"$\alpha$"), ("–", "--"), ("×", r"$\times$"))


def latex_escape(text: str) -> str:
    for plain_text, tex in LATEX_SYMBOLS:
        text = text.replace(plain_text, tex)
    return text


def latex(lines: Sequence[TableLine], caption: str) -> str:
    """A booktabs table (needs \\usepackage{booktabs})."""
    columns = "l" + "r" * (len(HEADERS) - 1)
    out = [r"\begin{table}[t]", r"\centering", r"\small",
           rf"\caption{{{latex_escape(caption)}}}", r"\label{tab:table1}",
           rf"\begin{{tabular}}{{{columns}}}", r"\toprule",
           " & ".join(latex_escape(h) for h in HEADERS) + r" \\", r"\midrule"]
    out += [" & ".join(latex_escape(c) for c in display_cells(line)) + r" \\" for line in lines]
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(out) + "\n"
