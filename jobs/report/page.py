"""The HTML report: one self-contained file (figures embedded as base64 PNG, no scripts, no
external resources) with Table 1, the claims and their figures, what was left out, the grid
and the provenance. Everything shown is escaped: run names and tags come from the store.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from jobs.report import formats, paper
from jobs.report.formats import FAIL, FORMATS, INCONCLUSIVE, NA, PASS, Claim, interval_text, summary
from jobs.report.stats import CONFIDENCE

STYLE = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;max-width:1250px;
 color:#1d1d1f;line-height:1.45;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:1px solid #ddd;padding-bottom:.2em;
 margin-top:2em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
th,td{border:1px solid #d0d0d0;padding:.25em .45em;text-align:right;vertical-align:top;
 white-space:nowrap}
.wide{overflow-x:auto}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left}
table.kv th{text-align:left}
td.text{text-align:left;font-family:ui-monospace,monospace;font-size:.85em;word-break:break-all;
 white-space:normal}
.banner{padding:.7em 1em;border-radius:6px;margin:1em 0;font-weight:600}
.partial{background:#fff1e0;border:1px solid #e8a25a} .complete{background:#e8f6ec;
 border:1px solid #6cbf84}
.verdict{display:inline-block;min-width:3.5em;text-align:center;border-radius:4px;
 padding:.1em .5em;font-weight:700;color:#fff;margin-right:.6em}
.PASS{background:#2e8b57} .FAIL{background:#c0392b} .NA{background:#8a8a8a}
.claim{border:1px solid #ddd;border-radius:6px;padding:.6em 1em;margin:.8em 0}
.claim p{margin:.3em 0} .muted{color:#666;font-size:.9em}
figure{margin:1em 0} figure img{max-width:100%;border:1px solid #eee}
figcaption{color:#555;font-size:.9em} code{font-size:.9em}
"""


@dataclass(frozen=True)
class ReportPage:
    """What the page shows; the caller has built every piece already."""

    title: str
    subtitle: str  # which sweep
    status: str  # complete, or PARTIAL SWEEP and what was left out
    partial: bool
    lines: Sequence[formats.TableLine]
    claims: Sequence[Claim]
    figures: Mapping[str, bytes]  # name -> PNG
    excluded: Sequence[tuple[str, str, str, str]]  # (run id, what, status, reason)
    missing: Sequence[str]
    grid: Sequence[tuple[str, str]]  # (setting, values)
    provenance: Sequence[tuple[str, str]]
    parent_params: Mapping[str, str]
    parent_tags: Mapping[str, str]
    timing: Sequence[tuple[str, str, str]] = ()  # (run id, what, why its CPU time is left out)
    timing_note: str = ""  # which code version and host the CPU figures are from
    captions: Mapping[str, str] = field(default_factory=dict)  # figure name -> caption


def esc(value) -> str:
    return html.escape(str(value), quote=True)


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], text_cols=()) -> str:
    """A table; ``text_cols`` are shown as left-aligned monospace text (ids, URIs, tags)."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = "".join(
        "<tr>" + "".join(f'<td class="text">{esc(c)}</td>' if i in text_cols else
                         f"<td>{esc(c)}</td>" for i, c in enumerate(r)) + "</tr>"
        for r in rows)
    css = ' class="kv"' if text_cols else ""
    return f"<table{css}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _figure(name: str, png: bytes, captions: Mapping[str, str] = MappingProxyType({})) -> str:
    """A figure, embedded; its caption from ``captions`` (jobs.report.figures.CAPTIONS: the
    caller passes them, so this page imports no figure code), else its name."""
    data = base64.b64encode(png).decode("ascii")
    caption = captions.get(name, name)
    return (f'<figure id="{esc(name)}"><img alt="{esc(caption)}" '
            f'src="data:image/png;base64,{data}"><figcaption>{esc(caption)}</figcaption>'
            "</figure>")


def _claims(claims: Sequence[Claim], figures: Mapping[str, bytes],
            captions: Mapping[str, str]) -> tuple[str, set[str]]:
    """Each claim's card, followed by those of its figures not shown yet (each figure is
    embedded once, beside the first claim that uses it; later claims link to it)."""
    shown: set[str] = set()
    parts = []
    for claim in claims:
        css = {PASS: "PASS", FAIL: "FAIL", INCONCLUSIVE: "INCONCLUSIVE", NA: "NA"}[claim.verdict]
        links = ", ".join(f'<a href="#{esc(f)}">{esc(f)}</a>' for f in claim.figures
                          if f in figures)
        headline = (f"<p><b>Statistic</b> (the deciding comparison, with its "
                    f"{CONFIDENCE:.0%} interval): {esc(claim.headline)}</p>"
                    if claim.headline != "–" else "")
        parts.append(
            f'<div class="claim" id="claim-{claim.number}"><p><span class="verdict {css}">'
            f"{esc(claim.verdict)}</span><b>Claim {claim.number}.</b> {esc(claim.statement)}</p>"
            f'<p class="muted">Test: {esc(claim.test)}</p>{headline}'
            + (_parts_table(claim) if claim.parts else f"<p>{esc(claim.evidence)}</p>")
            + (f'<p class="muted">Figures: {links}</p>' if links else "") + "</div>")
        for name in claim.figures:
            if name in figures and name not in shown:
                parts.append(_figure(name, figures[name], captions))
                shown.add(name)
    return "\n".join(parts), shown


def _parts_table(claim: Claim) -> str:
    """Every comparison of a claim: its statistic, interval, verdict and details."""
    fmt = FORMATS[claim.kind]
    rows = [(p.label, interval_text(p.statistic, p.low, p.high, fmt),
             p.verdict if p.decides else "reported", str(p.n_mazes), p.detail)
            for p in claim.parts]
    intro = f"<p>{esc(claim.context)}</p>" if claim.context else ""
    table = _table(("comparison", f"statistic [{CONFIDENCE:.0%} interval]", "verdict", "mazes",
                    "details"), rows)
    return intro + table.replace("<table>", '<table class="parts">', 1)


def render(page: ReportPage) -> str:
    """The whole report as one HTML document."""
    verdicts = summary(page.claims)
    table = _table(formats.HEADERS, [formats.display_cells(line) for line in page.lines])
    claims_html, shown = _claims(page.claims, page.figures, page.captions)
    rest = "\n".join(_figure(n, png, page.captions) for n, png in page.figures.items()
                     if n not in shown)
    return document(page, f"""<p><b>Claims:</b> {esc(verdicts)}</p>
<h2 id="table1">Table 1</h2>
<p class="muted">Ours: mean ± sample std over the runs of each row (mazes × seeds), then in
brackets the {CONFIDENCE:.0%} bootstrap interval of the mean (mazes resampled, a maze's seeds
together). CPU/Q is the geometric mean over mazes of a row's CPU time over Q-learning's on the
same maze and seed, the only CPU figure comparable with a SPARCstation's; Fast/PW total (on a
Fast row) is its mean total over PW's at the same λ and β, PW/Fast CPU (on a PW row) its CPU
time over Fast's, both paired by maze and seed, with bootstrap intervals.</p>
<p class="muted">{esc(page.timing_note)}</p>
<div class="wide">{table}</div>
<p class="muted">{esc(paper.LEGEND)}</p>
<h2 id="claims">The paper's claims</h2>
{claims_html}
<h2 id="figures">More figures</h2>
{rest or "<p>All figures are shown with the claims above.</p>"}""")


def document(page: ReportPage, body: str) -> str:
    """A report's HTML document: the title, which sweep and its status, ``body`` (the report's
    own: Table 1's, or a preset's, jobs.report.beyond and .scale), then the runs left out,
    the grid and the provenance."""
    banner_class = "partial" if page.partial else "complete"
    excluded = (_table(("run", "what", "status", "why left out"), page.excluded, text_cols=(0,))
                if page.excluded else "<p>None: every child run is in the table.</p>")
    missing = ("<ul>" + "".join(f"<li>{esc(m)}</li>" for m in page.missing) + "</ul>"
               if page.missing else "<p>None: every grid point has a run.</p>")
    timing = (_table(("run", "what", "why its CPU time is left out"), page.timing,
                     text_cols=(0,)) if page.timing else
              "<p>None: every CPU time in the table was measured by the sweep's code on its "
              "host.</p>")
    params = _table(("param", "value"), sorted(page.parent_params.items()), text_cols=(1,))
    tags = _table(("tag", "value"), sorted(page.parent_tags.items()), text_cols=(1,))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{esc(page.title)}</title><style>{STYLE}</style></head>
<body>
<h1>{esc(page.title)}</h1>
<p class="muted">{esc(page.subtitle)}</p>
<div class="banner {banner_class}">{esc(page.status)}</div>
{body}
<h2 id="left-out">Runs left out of the table</h2>
{excluded}
<h3>Grid points without a run</h3>
{missing}
<h3 id="timing">CPU times left out (timed by another code version or on another host)</h3>
{timing}
<h2 id="grid">Grid</h2>
{_table(("setting", "values"), page.grid, text_cols=(1,))}
<h2 id="provenance">Provenance</h2>
{_table(("item", "value"), page.provenance, text_cols=(1,))}
<details><summary>Parent run params</summary>{params}</details>
<details><summary>Parent run tags</summary>{tags}</details>
</body></html>
"""
