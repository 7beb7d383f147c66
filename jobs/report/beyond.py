"""The report of ``experiment=beyond`` (a sweep whose config says ``report: beyond``): the
learners beyond the paper (issue 19) beside Q-learning, PW and Fast Q(λ).

It is Table 1's report without the paper's claims, which are about Table 1's systems (the
λs of Fast and PW Q(λ) against each other) and are not tested here, so none can show as
FAIL: the table in Table 1's style (final and total performance and CPU time, mean ± std
and the 95% bootstrap interval of the mean over mazes, ``jobs.report.stats``; CPU/Q paired
by maze; the paper's cells only on the rows the paper has, at its β), the learning curves,
the CPU time against steps, and Figure 2's worst-case updates per step for the new learners
in a panel of their own (``jobs.report.figure2.worst_case_beyond``). ``jobs.report.table1``
builds it, writes it beside Table 1's (``<store dir>/reports/<parent run id>/``) and logs it
to the sweep's parent run under ``table1/``, as Table 1's.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from jobs import vocab
from jobs.report import figure2, figures, formats, page, paper, stats, table1, tables

KIND = "beyond"
CLAIMS_NOTE = ("The paper's claims are not tested for this preset: they compare Table 1's "
               "systems (Fast and PW Q(λ) at five λs); here the rows are the learners beyond "
               "the paper at one λ. The table and the figures are the result.")
TITLE = "Beyond the paper: Fast Watkins Q(λ), Fast Sarsa(λ), true online Sarsa(λ)"


def notes_for(sweep, selection) -> list[str]:
    """Table 1's notes (which sweep, complete or PARTIAL, code versions, where the CPU times
    come from), without the paper's claims, which are not tested here."""
    return [note.replace(", CPU ratios and claims 1-4 use", " and CPU ratios use")
            for note in table1.notes_for(sweep, selection)]


def draw_figures(rows, points, counts=None) -> dict[str, bytes]:
    """The learning curves, the CPU time against steps and the Figure 2 panel of the new
    learners (from ``counts`` if it has theirs, else counted from this code, once a version)."""
    beyond = [c for c in counts or () if c.algorithm in figure2.BEYOND]
    return {
        "beyond_curves": figures.curves_figure(
            rows, stats.curves_by_system(points, vocab.C_REWARD),
            "Learning curves (mean ± std over runs)", "reward per monitoring block"),
        "beyond_cpu": figures.curves_figure(
            rows, stats.curves_by_system(points, vocab.C_CPU),
            "CPU time (mean ± std over runs)", "CPU seconds of the learning loop"),
        "fig2_beyond": (figures.figure_2_beyond(beyond) if beyond
                        else figures.figure_2_beyond_of_this_code()),
    }


def html_page(title: str, notes: Sequence[str], selection, sweep, rows, body: str,
              images: dict[str, bytes], timing_note: str = "") -> str:
    """A self-contained HTML report in Table 1's page's frame (``jobs.report.page.document``:
    the banner, then ``body`` and the figures, then what was left out, the grid and the
    provenance); ``experiment=beyond`` and ``experiment=scale`` share it."""
    frame = page.ReportPage(
        title=title, subtitle=notes[0], status=" ".join(notes[1:]), partial=selection.partial,
        lines=(), claims=(), figures=images,
        excluded=[(e.point.run_id, e.point.describe, e.point.status, e.reason)
                  for e in selection.excluded],
        missing=selection.missing, grid=table1.grid_summary(selection, rows),
        provenance=table1.provenance(sweep), parent_params=sweep.params,
        parent_tags=sweep.tags,
        timing=[(e.point.run_id, e.point.describe, e.reason) for e in selection.timed_elsewhere],
        timing_note=timing_note, captions=figures.CAPTIONS)
    figures_html = "\n".join(page._figure(name, png, figures.CAPTIONS)
                              for name, png in images.items())
    return page.document(frame, f'<p class="muted">{page.esc(timing_note)}</p>\n{body}\n'
                                f'<h2 id="figures">Figures</h2>\n{figures_html}')


def left_out_markdown(selection) -> str:
    left_out = table1.left_out_lines(selection)
    timed = table1.timing_lines(selection)
    return (("\n## Left out of the table\n\n" + "\n".join(left_out) + "\n" if left_out else "")
            + ("\n## CPU times left out (timed by another code version or host)\n\n"
               + "\n".join(timed) + "\n" if timed else ""))


def build(sweep, selection, out_dir: Path, *, counts=None, retimed=None,
          retime_notes=()) -> table1.Report:
    """Write the report's files into ``out_dir``: beyond.md/.csv/.tex/.json, readme.md, the
    figures' PNGs and report.html."""
    rows = stats.table_rows(selection.included)
    lines = tables.table_lines(rows)
    base = notes_for(sweep, selection)  # which sweep, its status, ..., the timing
    notes = base + list(retime_notes)
    images = draw_figures(rows, selection.included, counts)
    preset = "" if sweep.preset == KIND else f" (preset {sweep.preset})"
    texts = {
        "beyond.md": f"# {TITLE}\n\n" + tables.markdown(lines, notes) + f"\n{CLAIMS_NOTE}\n"
                     + left_out_markdown(selection),
        "beyond.csv": tables.to_csv(lines, notes),
        "beyond.tex": tables.latex(lines, " ".join(notes)),
        "beyond.json": json.dumps(formats.json_safe({
            "parent_run_id": sweep.run_id, "report": KIND, "partial": selection.partial,
            "status": notes[1], "claims": CLAIMS_NOTE, "confidence": stats.CONFIDENCE,
            "table": tables.records(lines), "left_out": table1.left_out_lines(selection),
            "timing": {"code_version": selection.timing_reference[0],
                       "host": selection.timing_reference[1],
                       "left_out": table1.timing_lines(selection)}}),
            indent=2, ensure_ascii=False) + "\n",
        "readme.md": "\n".join([
            "## Beyond the paper", "",
            f"Made by `python -m jobs.sweep experiment=beyond`{preset} and `python -m "
            f"jobs.table1 --parent-run {sweep.run_id}`.", "",
            tables.markdown(lines, notes).rstrip(), "", CLAIMS_NOTE, ""]),
    }
    if retimed:
        texts[vocab.A_RETIMED] = json.dumps(retimed, indent=2, sort_keys=True) + "\n"
    table = page._table(tables.HEADERS, [tables.display_cells(line) for line in lines])
    body = ('<h2 id="table">The table</h2><p class="muted">Ours: mean ± sample std over the '
            f"runs of each row (mazes × seeds), then in brackets the {stats.CONFIDENCE:.0%} "
            "bootstrap interval of the mean (mazes resampled). CPU/Q: the geometric mean over "
            "mazes of a row's CPU time over Q-learning's on the same maze and seed. The "
            "paper's cells only where the paper has the row (its system at its β).</p>"
            f'<div class="wide">{table}</div><p class="muted">{page.esc(paper.LEGEND)}</p>'
            f"<p><b>Claims:</b> {page.esc(CLAIMS_NOTE)}</p>")
    texts["report.html"] = html_page(f"{TITLE}: {sweep.preset} sweep {sweep.run_id[:8]}",
                                     base[:-1] + list(retime_notes), selection, sweep, rows,
                                     body, images, base[-1])
    files = table1.write_files(out_dir, texts, images)
    return table1.Report(out_dir, files["report.html"], files, sweep, selection, rows, [], lines,
                         retimed=dict(retimed or {}), retime_notes=list(retime_notes))


def summary_text(report) -> str:
    """What the terminal shows at the end of the sweep: the table and where the files went."""
    out = notes_for(report.sweep, report.selection) + [
        "", tables.plain(report.lines), "", CLAIMS_NOTE, "", f"report: {report.html}"]
    if report.logged:
        out.append(f"logged to parent run {report.sweep.run_id} under artifacts "
                   f"{vocab.A_REPORT_DIR}/")
    return "\n".join(out)
