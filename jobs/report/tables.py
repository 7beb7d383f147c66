"""Table 1 as text: ours beside the paper's, as Markdown, CSV, LaTeX and plain columns.

Our cells are mean ± sample std over the runs of a row (mazes × seeds), then the 95%
bootstrap interval of the mean in brackets (mazes resampled, ``jobs.report.stats``); the CPU cells
count only runs timed by the sweep's code on its host. The ratios are paired by maze and
seed: CPU/Q and PW/Fast CPU are geometric means of the per-maze ratios, Fast/PW total a
ratio of the mean totals over the mazes both rows have, each with its bootstrap interval.
The paper's cells keep their uncertainty marks (``jobs.report.paper``). The header says which sweep
the table comes from and, for a partial sweep, that it is partial and what was left out.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

from jobs import vocab
from jobs.report import paper
from jobs.report.formats import (
    DASH,  # noqa: F401 - tables.DASH, as the reports use it
    HEADERS,
    TableLine,
    display_cells,
)
from jobs.report.stats import Ratio, Row, geometric_ratio, ratio_of_means


def _partner(rows: Sequence[Row], row: Row, algorithm: str) -> Row | None:
    """The row of ``algorithm`` with row's λ and β (the other learner of the same setting)."""
    return next((r for r in rows if r.algorithm == algorithm and r.lam == row.lam
                 and math.isclose(r.beta, row.beta, abs_tol=1e-12)), None)


def table_lines(rows: Sequence[Row]) -> list[TableLine]:
    """Pair each row with the paper's row of the same system, when the paper ran it with the
    same β (a row of another β is not the paper's experiment), and compute its paired ratios."""
    table = paper.load_table()
    q = next((r for r in rows if r.base_system == "Q-learning"), None)
    lines = []
    for row in rows:
        theirs = table.get(row.base_system)
        if theirs is not None and not math.isclose(theirs.beta, row.beta, abs_tol=1e-12):
            theirs = None
        ratio = (geometric_ratio(row.paired(vocab.M_CPU), q.paired(vocab.M_CPU))
                 if q is not None else Ratio.none())
        paper_ratio = paper.time_ratio_to_q(table, row.base_system) if theirs else math.nan
        fast_pw = pw_fast = None
        if row.algorithm == "fast" and (pw := _partner(rows, row, "pw")) is not None:
            fast_pw = ratio_of_means(row.paired(vocab.M_TOTAL), pw.paired(vocab.M_TOTAL))
        if row.algorithm == "pw" and (fast := _partner(rows, row, "fast")) is not None:
            pw_fast = geometric_ratio(row.paired(vocab.M_CPU), fast.paired(vocab.M_CPU))
        lines.append(TableLine(row, theirs, ratio, paper_ratio, fast_pw, pw_fast))
    return lines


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
    "final_mean", "final_std", "final_low", "final_high",
    "total_mean", "total_std", "total_low", "total_high",
    "cpu_n", "cpu_mean", "cpu_std", "cpu_low", "cpu_high",
    "cpu_ratio_q", "cpu_ratio_q_low", "cpu_ratio_q_high",
    "fast_pw_total_ratio", "fast_pw_total_ratio_low", "fast_pw_total_ratio_high",
    "pw_fast_cpu_ratio", "pw_fast_cpu_ratio_low", "pw_fast_cpu_ratio_high",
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
            "n_mazes": row.n_mazes, "n_seeds": row.n_seeds, "cpu_n": row.cpu.n,
            "optimum_mean": row.optimum.mean,
            "updates_per_step_mean": row.updates_per_step.mean,
            "paper_cpu_ratio_q": line.paper_cpu_ratio_q,
        }
        for name, stat in (("final", row.final), ("total", row.total), ("cpu", row.cpu)):
            record |= {f"{name}_mean": stat.mean, f"{name}_std": stat.std,
                       f"{name}_low": stat.low, f"{name}_high": stat.high}
        for name, ratio in (("cpu_ratio_q", line.cpu_ratio_q),
                            ("fast_pw_total_ratio", line.fast_over_pw_total),
                            ("pw_fast_cpu_ratio", line.pw_over_fast_cpu)):
            ratio = ratio or Ratio.none()
            record |= {name: ratio.value, f"{name}_low": ratio.low, f"{name}_high": ratio.high}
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
