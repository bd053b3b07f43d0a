"""A self-contained HTML report of a certified error map (figures embedded as PNG).

The report is a list of sections (:data:`SECTIONS`), each a function of the run's
:class:`ReportContext`. It shows the design and tolerances, the summary table (the paper's
Tables 2 / 4, for the witnessed lower and the certified upper bound), cross-sections at x = 0
of the per-point error
(the paper's Figs. 6 and 7) for both bounds and for the gap, a histogram, the worst pose with
its witness (which error sources, at which signs), and what is certified under which
assumptions.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import designs
from ._compat import tomllib
from .bounds.certify import certify
from .errors import TARGETS, Tolerances, error_problem
from .exceptions import InputError
from .rotations import tilt_azimuth
from .store import read_table
from .tables import per_point, summarize


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _section_figure(pts, spacing, columns, titles):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sec = pts[np.abs(pts["x"]) < 0.5 * spacing]
    fig, axes = plt.subplots(1, len(columns), figsize=(5.2 * len(columns), 4.2), squeeze=False)
    for ax, col, title in zip(axes[0], columns, titles):
        if len(sec):
            sc = ax.scatter(sec["y"], sec["z"], c=sec[col], s=max(4.0, 14 * spacing / 2),
                            marker="s", cmap="viridis_r")
            fig.colorbar(sc, ax=ax, label=col)
        ax.set_xlabel("y"), ax.set_ylabel("z"), ax.set_title(title)
        ax.set_aspect("equal")
    fig.tight_layout()
    return _png(fig)


def _histogram(pts):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.hist(pts["upper_mean"], bins=40, color="#3b6ea8")
    ax.set_xlabel("certified error (mean over orientations)"), ax.set_ylabel("points")
    fig.tight_layout()
    return _png(fig)


def _worst(ctx: ReportContext):
    """The worst pose, re-certified from the stored configuration, with its full witness."""
    table, meta, design, tol = ctx.table, ctx.meta, ctx.design, ctx.tolerances
    row = table.loc[table["upper"].idxmax()]
    R = tilt_azimuth(np.radians(row["tilt_deg"]), np.radians(row["azimuth_deg"]),
                     np.radians(row["spin_deg"]))
    p = np.array([row["x"], row["y"], row["z"]])
    prob = error_problem(design, p, R, tol, meta["target"])
    cert = certify(prob, meta["method"])
    rows = []
    if cert.witness is not None:
        c = cert.contributions(prob)
        for j in np.argsort(-c)[:12]:
            rows.append((prob.labels[j], cert.witness[j], c[j]))
    return row, cert, rows


def _table_html(df, fmt="{:.4f}") -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in [""] + list(df.columns))
    body = ""
    for idx, r in df.iterrows():
        cells = "".join(f"<td>{fmt.format(v) if isinstance(v, float) else html.escape(str(v))}"
                        "</td>" for v in r)
        body += f"<tr><th>{html.escape(str(idx))}</th>{cells}</tr>"
    return f"<table><tr>{head}</tr>{body}</table>"


@dataclass(frozen=True)
class ReportContext:
    """What every section of the report reads: the run's configuration, the table, the design."""

    meta: dict
    table: Any
    points: Any
    design: Any
    tolerances: Any


Section = Callable[[ReportContext], str]


def _overview(ctx: ReportContext) -> str:
    meta, table = ctx.meta, ctx.table
    status = table["status"].value_counts().to_dict()
    return f"""<h1>Certified {html.escape(meta['target'])} error: {html.escape(meta['design'])}</h1>
<p>Workspace volume {meta['volume']:g} at grid spacing {float(meta['spacing']):g}, orientation
cone {meta['cone_deg']:g}° ({table['orientation'].nunique()} orientations),
{table['point'].nunique()} points, {len(table)} poses. Method <code>{html.escape(meta['method'])}
</code>; status: {html.escape(', '.join(f'{k} {v}' for k, v in status.items()))}; largest
relative gap {table['relative_gap'].max():.2e}.</p>"""


def _tolerances(ctx: ReportContext) -> str:
    sources = {k.field for k in ctx.design.source_kinds}
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>±{np.max(v):g}"
        f"{'' if np.min(v) == np.max(v) else f' (min ±{np.min(v):g})'}"
        f"{'' if k in sources else ' (not a source of this design)'}</td></tr>"
        for k, v in ctx.meta["tolerances"].items())
    return f"<h2>Tolerances (half-widths of the box)</h2><table>{rows}</table>"


def _summary(ctx: ReportContext) -> str:
    unit = {"length": "length units"}.get(TARGETS[ctx.meta["target"]].unit,
                                          TARGETS[ctx.meta["target"]].unit)
    return f"""<h2>Summary over points (error of a point = mean over its orientations)</h2>
{_table_html(summarize(ctx.table))}
<p>Units: {unit}. <b>lower</b> is reached by an explicit corner of the tolerance box;
<b>upper</b> is proved.</p>"""


def _figures(ctx: ReportContext) -> str:
    spacing = float(ctx.meta["spacing"])
    sections = _section_figure(ctx.points, spacing, ["lower_mean", "upper_mean"],
                               ["lower bound (witnessed)", "upper bound (certified)"])
    gap = _section_figure(ctx.points, spacing, ["gap_max"], ["largest gap upper − lower"])
    hist = _histogram(ctx.points)
    return f"""<h2>Cross-section x = 0</h2><img src="{sections}" alt="cross-sections of the error at x = 0">
<h2>Gap between the bounds</h2><img src="{gap}" alt="gap at x = 0">
<h2>Distribution</h2><img src="{hist}" alt="histogram of the certified error">"""


def _worst_pose(ctx: ReportContext) -> str:
    row, cert, witness = _worst(ctx)
    wit_rows = "".join(f"<tr><td>{html.escape(lab)}</td><td>{'+' if x >= 0 else '−'}"
                       f"{abs(x):g}</td><td>{c:.4g}</td></tr>" for lab, x, c in witness)
    return f"""<h2>Worst pose</h2>
<p>Tool point ({row['x']:g}, {row['y']:g}, {row['z']:g}), tool axis tilted
{row['tilt_deg']:.1f}° towards azimuth {row['azimuth_deg']:.1f}°, spin {row['spin_deg']:.1f}°;
cond(J) = {row['cond_J']:.3g}. Certified interval [{cert.lower:.6g}, {cert.upper:.6g}]
({html.escape(cert.status)}). The witness corner: each error source at the sign below reaches
the lower bound; its largest contributions along the error direction:</p>
<table><tr><th>source</th><th>value</th><th>contribution</th></tr>{wit_rows}</table>"""


def _budget_and_statistics(ctx: ReportContext) -> str:
    """The tolerance budget (a bar chart of each field's share of the worst case, at the worst
    pose and on average over the map) and, when the run has it, the statistical view."""
    from .budget import SHARE_COLUMNS, budget_table

    if not all(c in ctx.table.columns for c in SHARE_COLUMNS):
        return ""
    import matplotlib.pyplot as plt

    b = budget_table(ctx.design, ctx.tolerances, ctx.table, ctx.meta["target"])
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(b) + 1.2))
    y = np.arange(len(b))
    ax.barh(y - 0.2, b["share"], 0.4, label="at the worst pose", color="#3b6ea8")
    ax.barh(y + 0.2, b["mean_share"], 0.4, label="mean over the map", color="#c9c36a")
    ax.set_yticks(y, list(b.index))
    ax.invert_yaxis()
    ax.set_xlabel("share of the certified worst case (at its witness)"), ax.legend()
    fig.tight_layout()
    img = _png(fig)
    out = f"""<h2>Tolerance budget</h2><img src="{img}" alt="each tolerance field's share of the
worst case">{_table_html(b, "{:.4g}")}
<p><b>share</b>: the field's part of the worst case at the witness corner of the worst pose
(the shares add up to 1); <b>sensitivity</b>: ∂upper/∂t, the growth of the worst case per unit
of the field's half-width; <b>mean_share</b> over every pose of the map; <b>largest_on</b>: the
fraction of poses where the field contributes most.</p>"""
    stats = ctx.meta.get("statistics")
    if stats and "rms" in ctx.table.columns:
        t = ctx.table
        law = ("independent, uniform on their boxes" if stats["distribution"] == "uniform"
               else f"independent, normal with ±t = {stats['sigma_factor']:g} σ")
        rows = [("certified worst case (upper)", t["upper"].mean(), t["upper"].max(), ""),
                ("RMS error (exact)", t["rms"].mean(), t["rms"].max(), "0"),
                ("95 % quantile", t["q95"].mean(), t["q95"].max(), f"{t['q95_err'].max():.2g}"),
                ("99.73 % quantile", t["q9973"].mean(), t["q9973"].max(),
                 f"{t['q9973_err'].max():.2g}")]
        if "p_exceed" in t.columns:
            rows.append((f"P(error > {stats['spec']:g})", t["p_exceed"].mean(),
                         t["p_exceed"].max(), f"≤ {t['p_exceed_hi'].max():.2g}"))
        body = "".join(f"<tr><th>{html.escape(n)}</th><td>{a:.4g}</td><td>{m:.4g}</td>"
                       f"<td>{html.escape(e)}</td></tr>" for n, a, m, e in rows)
        out += f"""<h2>Statistical view (not certified)</h2><div class="note"><p>With the
errors {law}: these describe random errors, not the worst case, which only <b>upper</b>
bounds. Quantiles from {stats['samples']} draws per pose, error bars at
{100 * stats['confidence']:g} % confidence.</p></div>
<table><tr><th></th><th>mean over poses</th><th>max over poses</th><th>error bar</th></tr>
{body}</table>"""
    return out


def _what_is_certified(ctx: ReportContext) -> str:
    target = html.escape(ctx.meta["target"])
    return f"""<h2>What is certified</h2><div class="note">
<p>For every pose listed, no combination of errors inside the tolerance box gives a first-order
tool {target} error above <b>upper</b>, and the witness corner gives
<b>lower</b>. "exact" means the two agree to rounding (1e-9 relative): the worst case is known.
</p><p>Assumptions: the first-order model δΠ = J⁻¹ K x of Jelenkovic &amp; Budin (eq. 7 and 16),
valid for tolerances small against the design (about 2e-3 of its size for 1 % accuracy);
every error source independent and anywhere in its box; the controller commands the nominal
actuators; the workspace is the grid of points reachable for every orientation of the cone,
and points between grid nodes are not certified.</p></div>
<p><small>hexcert {html.escape(ctx.meta['hexcert'])}</small></p>"""


SECTIONS: list[Section] = [_overview, _tolerances, _summary, _figures, _worst_pose,
                           _budget_and_statistics, _what_is_certified]
"""The report's sections in order: each renders its HTML from the :class:`ReportContext`; a new
section is one function added here."""

STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;
text-align:right}th{background:#f3f3f3}img{max-width:100%}.note{background:#f7f7e8;
padding:1em;border-left:4px solid #c9c36a}"""


def write_report(result_path, out_path) -> None:
    """Write the HTML report of the result table at ``result_path``; the run's configuration
    comes from the table file itself (:func:`hexcert.store.read_table`, which also verifies its
    rows), never from a file beside it."""
    result_path = Path(result_path)
    table = read_table(result_path)
    if "config" not in table.attrs or "volume" not in table.attrs:
        raise InputError(f"{result_path}: carries no run configuration (not a table written "
                         "by hexcert certify)")
    meta = dict(table.attrs["config"], volume=table.attrs["volume"])
    if not len(table):
        raise InputError(f"{result_path}: the table is empty (empty workspace)")
    design = designs.from_dict(tomllib.loads(meta["design_toml"]), meta["design"])
    tol = Tolerances(**{k: np.array(v) for k, v in meta["tolerances"].items()})
    ctx = ReportContext(meta, table, per_point(table), design, tol)
    body = "\n".join(section(ctx) for section in SECTIONS)
    doc = f"""<!doctype html><html><head><meta charset="utf-8">
<title>hexcert report: {html.escape(meta['design'])}</title>
<style>{STYLE}</style></head><body>
{body}
</body></html>"""
    tmp = Path(str(out_path) + ".tmp")
    tmp.write_text(doc, encoding="utf-8")
    tmp.replace(out_path)
