"""The report's figures as PNG bytes: Figures 4A, 4B and 2 of the paper, and two views of
Table 1 for the claims.

Figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas, never through
pyplot, so drawing needs no display and touches no global matplotlib state.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from jobs.report import figure2
from jobs.report.figure2 import EPSILON, GAMMA, N_ACTIONS, Counts, fast_average, pw_plateau
from jobs.report.stats import MeanCurve, Row
from qlambda.learners import REGISTRY

# The systems the paper drew in Figure 4 (NOTES.md §3).
PAPER_FIG4A = ("Q-learning", "Fast Q(0.5)", "Fast Q(0.7)", "Fast Q(0.95)")
PAPER_FIG4B = ("Q-learning", "Fast Q(0.7)", "Fast Q(0.9)", "Fast Q(0.99)",
               "PW Q(0.7)", "PW Q(0.9)", "PW Q(0.99)")
MAX_LINES = 7  # more rows than this: draw the paper's choice of systems instead of all
DPI = 110
OPTIMUM_SHARE = 0.95  # the reference line "95% of the optimum" in perf_by_lambda (not a test)
FIGURE2_SETTING = f"|A| = {N_ACTIONS}, ε = {EPSILON:g}, γ = {GAMMA:g}".replace("e-0", "e-")

# What each figure shows, for the report's captions
CAPTIONS = {
    "fig4a": "Figure 4A: reward per monitoring block against environment steps, mean ± std "
             f"over the runs of each system (mazes × seeds); with more than {MAX_LINES} rows, "
             f"the paper's systems ({', '.join(PAPER_FIG4A)}).",
    "fig4b": "Figure 4B: cumulative CPU seconds of the learning loop against environment steps, "
             f"mean ± std over runs; with more than {MAX_LINES} rows, the paper's systems "
             f"({', '.join(PAPER_FIG4B)}).",
    "fig2": f"Figure 2: worst-case Q-value updates per time step (every SAP occurs once, "
            f"{FIGURE2_SETTING}), counted by the real learners on a never-repeating stream.",
    "fig2_beyond": "Figure 2 beyond the paper: worst-case Q-value updates per time step of Fast "
                   "Watkins Q(λ), Fast Sarsa(λ) and true online Sarsa(λ) beside Fast Q(λ) (every "
                   f"SAP occurs once, {FIGURE2_SETTING}; the next action (t + 1) mod |A|, greedy "
                   "in the fresh state, so Watkins never cuts), counted by the real learners.",
    "beyond_curves": "Learning curves: reward per monitoring block against environment steps, "
                     "mean ± std over the runs of each system (mazes × seeds).",
    "beyond_cpu": "Cumulative CPU seconds of the learning loop against environment steps, "
                  "mean ± std over runs.",
    "scale": "ns per step (a run's CPU time over its steps) against the number of states, "
             "log-log, one line per learner at λ = 0.95 (left); against λ at the largest maze "
             "(right).",
    "cpu_by_lambda": "Mean CPU time per run against λ (bars: the 95% bootstrap interval of "
                     "the mean, mazes resampled; runs timed by the sweep's code on its host); "
                     "the line is Q-learning, its band Q-learning's interval.",
    "perf_by_lambda": "Mean total and final performance against λ (bars: the 95% bootstrap "
                      "interval of the mean, mazes resampled), with the mazes' optimum; the line "
                      "is Q-learning, its band Q-learning's interval.",
}


def _png(fig: Figure) -> bytes:
    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def palette(rows: Sequence[Row]) -> dict[str, tuple]:
    """Q-learning black; Fast Q(λ) blues, PW oranges, darker for larger λ: shades spread
    evenly over the rows of each algorithm, so neighbouring λs stay distinguishable; a
    learner with one row has its registry colour."""
    colors: dict[str, tuple] = {}
    for algorithm in {r.algorithm for r in rows}:
        group = sorted((r for r in rows if r.algorithm == algorithm),
                       key=lambda r: (r.lam, r.system))
        if algorithm == "q":
            colors.update({r.system: (0.0, 0.0, 0.0, 1.0) for r in group})
            continue
        if len(group) == 1 and algorithm in REGISTRY:  # one line: the learner's own colour
            colors[group[0].system] = to_rgba(REGISTRY[algorithm].color)
            continue
        cmap = colormaps[REGISTRY[algorithm].colormap if algorithm in REGISTRY else "Purples"]
        for i, row in enumerate(group):
            shade = 0.75 if len(group) == 1 else 0.45 + 0.5 * i / (len(group) - 1)
            colors[row.system] = cmap(shade)
    return colors


def figure_rows(rows: Sequence[Row], paper_choice: Sequence[str]) -> list[Row]:
    """All rows, or where there are too many to read, the paper's choice among them."""
    if len(rows) <= MAX_LINES:
        return list(rows)
    chosen = [r for r in rows if r.system in paper_choice]
    return chosen if len(chosen) >= 2 else list(rows[:MAX_LINES])


def _curve_figure(rows: Sequence[Row], curves: Mapping[str, MeanCurve], paper_choice,
                  title: str, ylabel: str) -> bytes:
    fig = Figure(figsize=(8, 5), layout="constrained")
    ax = fig.add_subplot()
    drawn = 0
    chosen = figure_rows([r for r in rows if r.system in curves], paper_choice)
    colors = palette(chosen)
    for row in chosen:
        curve = curves[row.system]
        ax.plot(curve.steps, curve.mean, color=colors[row.system], lw=1.6,
                ls="--" if row.algorithm == "pw" else "-", label=f"{row.system} (n={curve.n})")
        if curve.n > 1:
            ax.fill_between(curve.steps, curve.mean - curve.std, curve.mean + curve.std,
                            color=colors[row.system], alpha=0.15, lw=0)
        drawn += 1
    if not drawn:
        ax.text(0.5, 0.5, "no curves were recorded", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_title(title)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_formatter(EngFormatter())
    ax.grid(alpha=0.3)
    if drawn:
        ax.legend(fontsize=8, loc="best")
    return _png(fig)


def figure_4a(rows: Sequence[Row], curves: Mapping[str, MeanCurve]) -> bytes:
    """Learning curves: reward per monitoring block, mean ± std across mazes (and seeds)."""
    return _curve_figure(rows, curves, PAPER_FIG4A,
                         "Figure 4A: learning curves (mean ± std over runs)",
                         "reward per monitoring block")


def figure_4b(rows: Sequence[Row], curves: Mapping[str, MeanCurve]) -> bytes:
    """CPU time against steps, mean ± std across mazes (and seeds)."""
    return _curve_figure(rows, curves, PAPER_FIG4B,
                         "Figure 4B: CPU time (mean ± std over runs)",
                         "CPU seconds of the learning loop")


def figure_2(counts: Sequence[Counts]) -> bytes:
    """Worst-case Q-value updates per step of PW and Fast Q(λ), with the paper's bounds."""
    return _worst_case_figure(
        counts, f"Figure 2: worst-case Q-value updates per time step ({FIGURE2_SETTING})",
        lambda lam: ((pw_plateau(lam) + 1, "tab:orange", "log ε / log γλ + 1"),
                     (fast_average(), "tab:blue", "2|A| + 3")))


def figure_2_beyond(counts: Sequence[Counts]) -> bytes:
    """Figure 2's panels for the learners beyond the paper (and Fast Q(λ)): their bound is
    2|A| + 2 (lazy rescaling: no sweeps)."""
    return _worst_case_figure(
        counts, f"Beyond the paper: worst-case updates per time step ({FIGURE2_SETTING})",
        lambda lam: ((fast_average(), "tab:blue", "2|A| + 3"),
                     (fast_average() - 1, "tab:red", "2|A| + 2")),
        styles=("-", "--", "-.", ":"))  # the three lazy learners' counts coincide


def _worst_case_figure(counts: Sequence[Counts], title: str, guides,
                       styles: Sequence = ("-",)) -> bytes:
    """One panel a λ: each learner's updates per step (the i-th in ``styles[i]``), and
    ``guides(λ)``'s horizontal lines ((value, colour, label) each)."""
    lambdas = sorted({c.lam for c in counts})
    fig = Figure(figsize=(8, 2.6 * len(lambdas) + 0.6), layout="constrained")
    axes = fig.subplots(len(lambdas), 1, sharex=True, squeeze=False)[:, 0]
    for ax, lam in zip(axes, lambdas, strict=True):
        for i, c in enumerate(c for c in counts if c.lam == lam):
            steps = np.arange(1, c.per_step.size + 1)
            known = REGISTRY.get(c.algorithm)
            tint, name = (known.color, known.legend) if known else ("tab:green", c.algorithm)
            ax.plot(steps, c.per_step, color=tint, lw=1, ls=styles[i % len(styles)],
                    label=f"{name}: mean {c.mean:.1f} updates/step")
        for value, tint, label in guides(lam):
            ax.axhline(value, color=tint, ls=":", lw=1, label=label)
        ax.set_yscale("log")
        ax.set_ylabel("updates per step")
        ax.set_title(f"λ = {lam:g}", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("time step (every SAP occurs once)")
    fig.suptitle(title)
    return _png(fig)


def figure_2_of_this_code() -> bytes:
    """Figure 2 counted from this checkout's learners (``figure2.worst_case``), drawn once
    per version of the code that counts and draws it and then read back."""
    key = figure2.code_key(Path(__file__).read_bytes(), matplotlib.__version__)
    return figure2.cached(f"figure2-{key}.png", lambda: figure_2(figure2.worst_case()))


def figure_2_beyond_of_this_code() -> bytes:
    """The beyond panel counted from this checkout's learners, once per version of the code."""
    key = figure2.code_key(Path(__file__).read_bytes(), matplotlib.__version__)
    return figure2.cached(f"figure2-beyond-{key}.png",
                          lambda: figure_2_beyond(figure2.worst_case_beyond()))


def curves_figure(rows: Sequence[Row], curves: Mapping[str, MeanCurve], title: str,
                  ylabel: str) -> bytes:
    """Every row's mean curve (Figure 4's drawing without its choice of systems)."""
    return _curve_figure(rows, curves, (), title, ylabel)


def _by_lambda_panel(ax, rows: Sequence[Row], metric: str, ylabel: str):
    for algorithm, entry in REGISTRY.items():
        if algorithm == "q":  # a line across, below
            continue
        group = sorted((r for r in rows if r.algorithm == algorithm), key=lambda r: r.lam)
        if not group:
            continue
        stats = [getattr(r, metric) for r in group]
        ax.errorbar([r.lam for r in group], [s.mean for s in stats], yerr=interval_bars(stats),
                    marker=entry.marker, capsize=3, color=entry.color, label=entry.legend)
    q = next((r for r in rows if r.algorithm == "q"), None)
    if q is not None:
        stat = getattr(q, metric)
        ax.axhline(stat.mean, color="black", lw=1, label="Q-learning")
        if not (np.isnan(stat.low) or np.isnan(stat.high)):
            ax.axhspan(stat.low, stat.high, color="black", alpha=0.08, lw=0)
    ax.set_xlabel("λ")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def interval_bars(stats: Sequence) -> np.ndarray:
    """Error bars from each mean to the ends of its 95% interval (none where it has none)."""
    below = [0.0 if np.isnan(s.low) else max(s.mean - s.low, 0.0) for s in stats]
    above = [0.0 if np.isnan(s.high) else max(s.high - s.mean, 0.0) for s in stats]
    return np.array([below, above])


def cpu_by_lambda(rows: Sequence[Row]) -> bytes:
    """Mean CPU time against λ (claims 1 to 4)."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    _by_lambda_panel(ax, rows, "cpu", "CPU seconds per run (mean, 95% interval)")
    ax.set_ylim(bottom=0)
    ax.set_title("CPU time against λ")
    ax.legend(fontsize=8)
    return _png(fig)


def perf_by_lambda(rows: Sequence[Row]) -> bytes:
    """Mean total and final performance against λ, with the optimum (claims 5 to 7)."""
    fig = Figure(figsize=(10, 4.5), layout="constrained")
    total_ax, final_ax = fig.subplots(1, 2)
    _by_lambda_panel(total_ax, rows, "total", "total performance (mean, 95% interval)")
    _by_lambda_panel(final_ax, rows, "final", "final performance (mean, 95% interval)")
    optimum = [r.optimum.mean for r in rows if not np.isnan(r.optimum.mean)]
    if optimum:
        best = float(np.mean(optimum))
        final_ax.axhline(best, color="tab:green", ls="--", lw=1, label="optimum")
        final_ax.axhline(OPTIMUM_SHARE * best, color="tab:green", ls=":", lw=1,
                         label=f"{OPTIMUM_SHARE:.0%} of optimum")
    total_ax.set_title("total performance against λ")
    final_ax.set_title("final performance against λ")
    total_ax.legend(fontsize=8)
    final_ax.legend(fontsize=8)
    return _png(fig)
