"""The report of ``experiment=scale`` (``report: scale``): how a step's cost grows with the
maze, ``python -m jobs.bench --scale`` as a sweep.

A run's ns/step is its CPU time (``cpu_time_s``, the learning loop's, measured by the
worker) over its steps (its ``steps`` param), ×10⁹; a system's figure at a maze size is the
median over that size's runs (mazes × seeds: experiment=scale runs 3 seeds, so that a run
slowed by another program on the machine does not move the figure). Only runs timed by the
sweep's code version on its host count (``jobs.report.results``), as in Table 1. |S| is
size² (the core counts the wall fields as states too).

The figure (``scale.png``): ns/step against |S|, log-log, one line per learner at λ = 0.95
(or the λ nearest to it), and ns/step against λ at the largest maze. The table: ns/step of
every system at every size. The findings, each a measured ratio: Fast Q(λ)'s largest over
smallest ns/step across the sizes (issue 19's target: within 2×), and Fast Watkins Q(λ)'s
and Q-learning's; naive Q(λ)'s (it updates |S||A| SAPs a step) and its log-log slope; PW
Q(λ)'s slowest λ over its fastest at each size (its history list grows with λ).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from jobs import vocab
from jobs.report import figures, formats, page, stats, table1, tables
from jobs.report.beyond import html_page, left_out_markdown, notes_for
from qlambda.learners import REGISTRY

KIND = "scale"
TITLE = "How a step's cost grows with the maze"
LAMBDA = 0.95  # the figure's λ (issue 19: q, fast, watkins, pw and naive at 0.95)
FAST_SPREAD = 2.0  # issue 19: Fast within 2x from the smallest maze to the largest


@dataclass(frozen=True)
class Timing:
    """One run's cost: ns per step at its maze size."""

    system: str  # "Fast Q(0.95)"
    algorithm: str
    lam: float
    size: int
    states: int
    steps: int
    cpu_s: float
    run_id: str

    @property
    def ns_per_step(self) -> float:
        return self.cpu_s / self.steps * 1e9


def timings(points: Sequence) -> list[Timing]:
    """Each run timed by the sweep's code on its host (``timed_here``) with a CPU time."""
    out = []
    for p in points:
        cpu = p.metrics.get(vocab.M_CPU)
        steps = int(float(p.params.get("steps", 0) or 0))
        size = int(float(p.params.get("maze_size", 0) or 0))
        if not getattr(p, "timed_here", True) or cpu is None or not steps or not size:
            continue
        out.append(Timing(p.system, "q" if p.system == "Q-learning" else p.algorithm,
                          0.0 if p.system == "Q-learning" else p.lam, size, size * size,
                          steps, float(cpu), p.run_id))
    return out


def series(runs: Sequence[Timing]) -> dict[str, dict[int, float]]:
    """system -> {|S|: median ns/step}, systems in the table's order."""
    grouped: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    order = {}
    for t in runs:
        grouped[t.system][t.states].append(t.ns_per_step)
        order[t.system] = stats.system_sort_key(t.algorithm, t.lam, t.system)
    return {system: {s: float(np.median(v)) for s, v in sorted(grouped[system].items())}
            for system in sorted(grouped, key=order.get)}


def _by_system(runs: Sequence[Timing]) -> dict[str, tuple[str, float]]:
    return {t.system: (t.algorithm, t.lam) for t in runs}


def _spread(values: Mapping[int, float]) -> float:
    finite = [v for v in values.values() if v > 0]
    return max(finite) / min(finite) if len(finite) > 1 else math.nan


def slope(values: Mapping[int, float]) -> float:
    """d log(ns/step) / d log |S|: 0 for a flat cost, 1 for a cost proportional to |S|."""
    xs = [math.log(s) for s, v in values.items() if v > 0]
    ys = [math.log(v) for v in values.values() if v > 0]
    return float(np.polyfit(xs, ys, 1)[0]) if len(set(xs)) > 1 else math.nan


def findings(runs: Sequence[Timing]) -> list[dict]:
    """The measured ratios (see the module docstring); ``target`` only where issue 19 set one."""
    data, kind = series(runs), _by_system(runs)
    out = []
    for system, values in data.items():
        algorithm, lam = kind[system]
        if algorithm in ("q", "fast", "watkins", "sarsa", "true_online_sarsa", "naive"):
            spread = _spread(values)
            found = {"finding": f"{system}: largest / smallest ns/step across the maze sizes",
                     "value": spread, "slope": slope(values)}
            if algorithm == "fast":
                found |= {"target": f"<= {FAST_SPREAD:g}",
                          "met": bool(spread <= FAST_SPREAD) if math.isfinite(spread) else None}
            out.append(found)
    sizes = sorted({t.states for t in runs})
    for states in sizes:
        pw = {kind[s][1]: v[states] for s, v in data.items()
              if kind[s][0] == "pw" and states in v}
        if len(pw) > 1:
            lams = sorted(pw)
            growing = all(pw[a] < pw[b] for a, b in zip(lams, lams[1:], strict=False))
            out.append({"finding": f"PW Q(λ) at |S| = {states:,}: ns/step at λ = {lams[-1]:g} "
                                   f"over λ = {lams[0]:g}",
                        "value": pw[lams[-1]] / pw[lams[0]],
                        "grows_with_lambda": growing})
    return out


def findings_lines(found: Sequence[dict]) -> list[str]:
    lines = []
    for f in found:
        text = f"- {f['finding']}: {f['value']:.2f}"
        if math.isfinite(f.get("slope", math.nan)):
            text += f" (log-log slope {f['slope']:.2f})"
        if "target" in f:
            text += f"; target {f['target']}: {'met' if f['met'] else 'NOT met'}"
        if "grows_with_lambda" in f:
            text += ("; grows at every step of λ" if f["grows_with_lambda"]
                     else "; not monotone in λ")
        lines.append(text)
    return lines


def table_cells(data: Mapping[str, Mapping[int, float]]) -> tuple[list[str], list[list[str]]]:
    """The table's header and rows: a system's ns/step at each size, and its max/min."""
    sizes = sorted({s for v in data.values() for s in v})
    head = ["System"] + [f"{int(round(math.sqrt(s)))}² = {s:,}" for s in sizes] + ["max/min"]
    rows = []
    for system, values in data.items():
        spread = _spread(values)
        rows.append([system] + [f"{values[s]:,.1f}" if s in values else tables.DASH
                                for s in sizes]
                    + [tables.DASH if math.isnan(spread) else f"{spread:.2f}"])
    return head, rows


def table_markdown(data: Mapping[str, Mapping[int, float]]) -> str:
    head, rows = table_cells(data)
    body = [head, ["---"] + ["---:"] * (len(head) - 1), *rows]
    return "\n".join("| " + " | ".join(row) + " |" for row in body) + "\n"


def to_csv(runs: Sequence[Timing]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["system", "algorithm", "lambda", "maze_size", "states", "steps",
                     "cpu_time_s", "ns_per_step", "run_id"])
    for t in sorted(runs, key=lambda t: (stats.system_sort_key(t.algorithm, t.lam, t.system),
                                         t.states)):
        writer.writerow([t.system, t.algorithm, t.lam, t.size, t.states, t.steps,
                         f"{t.cpu_s:.9g}", f"{t.ns_per_step:.6g}", t.run_id])
    return buffer.getvalue()


def _nearest(lams, target: float):
    return min(lams, key=lambda lam: (abs(lam - target), -lam)) if lams else None


def figure(runs: Sequence[Timing]) -> bytes:
    """ns/step against |S| (log-log) a learner at λ nearest 0.95; ns/step against λ at the
    largest maze."""
    data, kind = series(runs), _by_system(runs)
    fig = Figure(figsize=(12, 5), layout="constrained")
    left, right = fig.subplots(1, 2)
    by_algorithm = defaultdict(list)
    for system, (algorithm, lam) in kind.items():
        by_algorithm[algorithm].append((lam, system))
    for algorithm in sorted(by_algorithm, key=lambda a: REGISTRY[a].order if a in REGISTRY
                            else 99):
        entry = REGISTRY.get(algorithm)
        lam = _nearest([lam for lam, _ in by_algorithm[algorithm]], LAMBDA)
        system = next(s for m, s in by_algorithm[algorithm] if m == lam)
        values = data[system]
        left.plot(list(values), list(values.values()), marker=entry.marker if entry else "o",
                  color=entry.color if entry else None, label=system)
        if algorithm in ("q", "naive") or len(by_algorithm[algorithm]) < 2:
            continue
        largest = max(values)
        points = sorted((m, data[s][largest]) for m, s in by_algorithm[algorithm]
                        if largest in data[s])
        right.plot([m for m, _ in points], [v for _, v in points],
                   marker=entry.marker if entry else "o", color=entry.color if entry else None,
                   label=f"{entry.legend if entry else algorithm}, |S| = {largest:,}")
    left.set_xscale("log")
    left.set_yscale("log")
    left.set_xlabel("states |S|")
    left.set_ylabel("ns per step (CPU time / steps)")
    left.set_title("cost of a step against the maze's size")
    right.set_yscale("log")
    right.set_xlabel("λ")
    right.set_ylabel("ns per step")
    right.set_title("against λ, at the largest maze")
    for ax in (left, right):
        ax.grid(alpha=0.3, which="both")
        if ax.lines:
            ax.legend(fontsize=8)
    return figures._png(fig)


def build(sweep, selection, out_dir: Path, *, counts=None, retimed=None,
          retime_notes=()) -> table1.Report:
    """Write scale.md/.csv/.json, scale.png, readme.md and report.html into ``out_dir``."""
    rows = stats.table_rows(selection.included)
    # the MLflow table (final, total and CPU time of each row: a system at a maze size)
    lines = [tables.TableLine(row, None, stats.Ratio.none(), math.nan) for row in rows]
    runs = timings(selection.included)
    data = series(runs)
    found = findings(runs)
    base = notes_for(sweep, selection)
    notes = base + list(retime_notes)
    images = {"scale": figure(runs)}
    table = table_markdown(data)
    text = "\n".join([f"# {TITLE}", "", *notes, "",
                      "ns per step (a run's CPU time over its steps; the median of its runs):",
                      "",
                      table, "Findings (measured):", "", *findings_lines(found), ""])
    texts = {
        "scale.md": text + left_out_markdown(selection),
        "scale.csv": to_csv(runs),
        "scale.json": json.dumps(formats.json_safe({
            "parent_run_id": sweep.run_id, "report": KIND, "partial": selection.partial,
            "status": notes[1], "ns_per_step": {s: {str(k): v for k, v in values.items()}
                                                for s, values in data.items()},
            "findings": found, "runs": len(runs)}), indent=2, ensure_ascii=False) + "\n",
        "readme.md": "\n".join([f"## {TITLE}", "", "Made by `python -m jobs.sweep "
                                "experiment=scale` and `python -m jobs.table1 --parent-run "
                                f"{sweep.run_id}`.", "", table, *findings_lines(found), ""]),
    }
    html_table = page._table(*table_cells(data))
    body = ('<h2 id="table">ns per step</h2>'
                "<p class=\"muted\">A run's CPU time (the learning loop's) over its steps, the "
            "median of the runs of a system at a maze size; |S| = size².</p>"
            f'<div class="wide">{html_table}</div><h2 id="findings">Findings (measured)</h2>'
            "<ul>" + "".join(f"<li>{page.esc(x[2:])}</li>" for x in findings_lines(found))
            + "</ul>")
    texts["report.html"] = html_page(f"{TITLE}: {sweep.preset} sweep {sweep.run_id[:8]}",
                                     base[:-1] + list(retime_notes), selection, sweep, rows,
                                     body, images, base[-1])
    files = table1.write_files(out_dir, texts, images)
    return table1.Report(out_dir, files["report.html"], files, sweep, selection, rows, [],
                         lines, retimed=dict(retimed or {}), retime_notes=list(retime_notes))


def summary_text(report) -> str:
    runs = timings(report.selection.included)
    out = notes_for(report.sweep, report.selection) + [
        "", table_markdown(series(runs)), *findings_lines(findings(runs)), "",
        f"report: {report.html}"]
    if report.logged:
        out.append(f"logged to parent run {report.sweep.run_id} under artifacts "
                   f"{vocab.A_REPORT_DIR}/")
    return "\n".join(out)
