"""A self-contained HTML report of a certified error map, for an engineer to send on.

The report is a list of sections (:data:`SECTIONS`), each a function of the run's
:class:`ReportContext` that renders one jinja2 template of ``hexcert/templates/`` (shipped as
package data). It opens with the headline — the certified worst case over the map, with a
verdict against a specification — then draws the design with its parameters, lists the
tolerances, the statistics over points (the paper's Tables 2 / 4), cross-sections at x = 0 (the
paper's Figs. 6 and 7) for both bounds and the gap, a histogram, an interactive 3D view
(plotly, optional: ``hexcert[interactive]``; the plotly.js bundle is inlined, so the page works
offline), the worst pose with its witness in words, the assumptions and the provenance.

Everything comes from the table file itself (:func:`hexcert.store.read_table`): a copy moved to
another folder gives the same report. Figures are embedded as PNG. Errors are shown in the
design's length unit (position) or in degrees / µrad (orientation; radians in the table).
"""

from __future__ import annotations

import base64
import io
import os
import re
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import designs
from ._compat import tomllib
from .bounds.certify import certify
from .errors import Tolerances, error_problem
from .exceptions import InputError
from .rotations import tilt_azimuth
from .store import read_table
from .tables import model_of, per_point, summarize

ANGLE_UNITS = {"deg": 180.0 / np.pi, "urad": 1e6, "mrad": 1e3, "rad": 1.0}
"""Units an orientation error may be shown in, and their factor from radians."""
ANGLE_SYMBOLS = {"deg": "°", "urad": "µrad", "mrad": "mrad", "rad": "rad"}
"""How each angle unit is printed."""
SOURCE_NAMES = {"dq": "strut length", "ds": "slider position", "db": "base joint",
                "c": "base joint centre", "da": "platform joint", "d": "platform joint centre"}
"""Error-source kinds (:mod:`hexcert.sources`) in words."""
TOLERANCE_NAMES = {"strut_length": "strut length", "slider": "slider position along its rail",
                   "base_joint": "base joint position", "base_joint_centre": "base joint centre",
                   "platform_joint": "platform joint position",
                   "platform_joint_centre": "platform joint centre"}
"""Fields of :class:`hexcert.Tolerances` in words."""
FEW_POINTS = 300
"""A map of fewer grid points than this is coarse; the command line warns."""
_LABEL = re.compile(r"^([a-z]+)\[(\d+)\](?:\.([xyz]))?$")


def readable(label: str) -> str:
    """An error-source label in words, struts and joints numbered from 1.

    >>> readable("dq[2]"), readable("db[1].y"), readable("d[0].z")
    ('strut length 3', 'base joint 2, y', 'platform joint centre 1, z')
    """
    m = _LABEL.match(label)
    if not m or m.group(1) not in SOURCE_NAMES:
        return label
    text = f"{SOURCE_NAMES[m.group(1)]} {int(m.group(2)) + 1}"
    return text + (f", {m.group(3)}" if m.group(3) else "")


def num(x: float, digits: int = 4) -> str:
    """A number in plain positional notation (no exponent), ``digits`` significant digits
    (integers of more digits in full).

    >>> num(32080.4), num(0.000123456), num(0.37051), num(2.0)
    ('32080', '0.0001235', '0.3705', '2')
    """
    x = float(x)
    if not np.isfinite(x):
        return str(x)
    if abs(x) >= 10 ** digits:
        text = f"{x:.0f}"
    else:
        text = np.format_float_positional(x, precision=digits, unique=False, fractional=False,
                                          trim="-")
        text = text.rstrip(".")
    return text


@dataclass(frozen=True)
class Display:
    """How errors are shown: the unit's name and its factor from the table's values."""

    unit: str
    factor: float

    @classmethod
    def of(cls, units: dict, angle_unit: str | None = None) -> Display:
        """Length errors in the design's unit; angle errors (``rad`` in the table) in
        ``angle_unit`` (default degrees)."""
        if units.get("error") != "rad":
            return cls(units.get("error", "length units"), 1.0)
        a = angle_unit or "deg"
        if a not in ANGLE_UNITS:
            raise InputError(f"angle unit: expected one of {', '.join(ANGLE_UNITS)}, got {a!r}")
        return cls(ANGLE_SYMBOLS[a], ANGLE_UNITS[a])

    def __call__(self, x, digits: int = 4) -> str:
        return num(float(x) * self.factor, digits)


@dataclass(frozen=True)
class ReportContext:
    """What every section of the report reads: the run's configuration, the table, the design,
    and how its values are shown."""

    meta: dict
    table: Any
    points: Any
    design: Any
    tolerances: Any
    display: Display
    units: dict
    provenance: dict
    spec: float | None = None


Section = Callable[[ReportContext], str]


def _env():
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("hexcert", "templates"),
                              autoescape=True, undefined=jinja2.StrictUndefined,
                              keep_trailing_newline=True)


def render(template: str, **values) -> str:
    """Render the template ``hexcert/templates/<template>`` with ``values``."""
    return _env().get_template(template).render(**values)


# --- figures -----------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    _plt().close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _section_figure(ctx: ReportContext, columns, titles, label):
    plt = _plt()
    pts, spacing, length = ctx.points, float(ctx.meta["spacing"]), ctx.units["length"]
    sec = pts[np.abs(pts["x"]) < 0.5 * spacing]
    fig, axes = plt.subplots(1, len(columns), figsize=(5.2 * len(columns), 4.2), squeeze=False)
    for ax, col, title in zip(axes[0], columns, titles):
        if len(sec):
            sc = ax.scatter(sec["y"], sec["z"], c=sec[col] * ctx.display.factor,
                            s=max(4.0, 14 * spacing / 2), marker="s", cmap="viridis_r")
            fig.colorbar(sc, ax=ax, label=f"{label} ({ctx.display.unit})")
        ax.set_xlabel(f"y ({length})"), ax.set_ylabel(f"z ({length})"), ax.set_title(title)
        ax.set_aspect("equal")
    fig.tight_layout()
    return _png(fig)


def _histogram(ctx: ReportContext):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.hist(ctx.points["upper_mean"] * ctx.display.factor, bins=40, color="#3b6ea8")
    ax.set_xlabel(f"certified error, mean over orientations ({ctx.display.unit})")
    ax.set_ylabel("grid points")
    fig.tight_layout()
    return _png(fig)


def design_geometry(design) -> dict:
    """The drawn parts at the nominal pose, in the base frame: ``base`` (6, 3) base-side
    joints, ``platform`` (6, 3) platform joints, ``tool`` (3,) the tool point, ``axis`` (3,)
    the tool axis, and for a guideway design ``rails`` (6, 2, 3)."""
    p, R = design.nominal_pose()
    A = p + design.platform_joints @ R.T
    legs = design.solve_legs(A[None])
    geo = {"base": legs.base[0], "platform": A, "tool": p, "axis": R[:, 2]}
    if hasattr(design, "rail_start"):
        geo["rails"] = np.stack([design.rail_start, design.rail_end], axis=1)
    return geo


def _ring(points):
    """Points ordered by azimuth and closed, for drawing a base or platform outline."""
    c = points.mean(axis=0)
    order = np.argsort(np.arctan2(points[:, 1] - c[1], points[:, 0] - c[0]))
    ring = points[order]
    return np.vstack([ring, ring[:1]])


def _drawing(design, length: str) -> str:
    plt = _plt()
    g = design_geometry(design)
    fig = plt.figure(figsize=(11, 4.6))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    for ax, dims in ((ax3, (0, 1, 2)), (top, (0, 1))):
        def line(pts, **kw):
            ax.plot(*[pts[:, k] for k in dims], **kw)  # noqa: B023

        if "rails" in g:
            for k, r in enumerate(g["rails"]):
                line(r, color="#999", lw=4, alpha=0.6, label="rails" if k == 0 else None)
        line(_ring(g["base"]), color="#555", lw=1.5, label="base")
        line(_ring(g["platform"]), color="#b5651d", lw=2, label="platform")
        for i in range(6):
            line(np.stack([g["base"][i], g["platform"][i]]), color="#3b6ea8", lw=2,
                 label="struts" if i == 0 else None)
        ax.scatter(*[g["tool"][k] for k in dims], color="#c0392b", s=25, label="tool point")
        for i in range(6):
            mid = 0.5 * (g["base"][i] + g["platform"][i])
            ax.text(*[mid[k] for k in dims], f" {i + 1}", color="#1f3f66", fontsize=9)
    tip = g["tool"] + 0.25 * design.size * g["axis"]
    ax3.plot(*np.stack([g["tool"], tip]).T, color="#c0392b", lw=1)
    ax3.set_xlabel(f"x ({length})"), ax3.set_ylabel(f"y ({length})")
    ax3.set_zlabel(f"z ({length})")
    ax3.set_title("nominal pose")
    pts = np.vstack([g["base"], g["platform"], g["tool"][None]])
    span = float(np.ptp(pts, axis=0).max())
    mid = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    for setlim, k in ((ax3.set_xlim, 0), (ax3.set_ylim, 1), (ax3.set_zlim, 2)):
        setlim(mid[k] - span / 2, mid[k] + span / 2)
    top.set_xlabel(f"x ({length})"), top.set_ylabel(f"y ({length})")
    top.set_title("top view, struts numbered 1 to 6")
    top.set_aspect("equal")
    top.legend(loc="upper left", bbox_to_anchor=(1.02, 1), fontsize=8)
    fig.tight_layout()
    return _png(fig)


def interactive_figure(ctx: ReportContext) -> str | None:
    """The plotly 3D view (an HTML fragment with plotly.js inlined), or ``None`` without
    plotly."""
    try:
        import plotly.graph_objects as go
    except ImportError:
        return None
    pts, d, length = ctx.points, ctx.display, ctx.units["length"]
    err = pts["upper_max"].to_numpy() * d.factor
    text = [f"certified {num(e)} {d.unit}" for e in err]
    fig = go.Figure()
    fig.add_trace(go.Scatter3d(
        x=pts["x"], y=pts["y"], z=pts["z"], mode="markers", name="grid points", text=text,
        marker={"size": 2.5, "color": err, "colorscale": "Viridis", "reversescale": True,
                "colorbar": {"title": {"text": f"certified error ({d.unit})"}}},
        hovertemplate="(%{x}, %{y}, %{z}) " + length + "<br>%{text}<extra></extra>"))
    g = design_geometry(ctx.design)

    def lines(segments, name, color, width):
        xs, ys, zs = [], [], []
        for s in segments:
            xs += [*s[:, 0], None]
            ys += [*s[:, 1], None]
            zs += [*s[:, 2], None]
        fig.add_trace(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", name=name,
                                   line={"color": color, "width": width}, hoverinfo="name"))

    if "rails" in g:
        lines(list(g["rails"]), "rails", "#999999", 8)
    lines([_ring(g["base"])], "base", "#555555", 4)
    lines([_ring(g["platform"])], "platform (nominal pose)", "#b5651d", 5)
    lines([np.stack([g["base"][i], g["platform"][i]]) for i in range(6)], "struts 1-6",
          "#3b6ea8", 5)
    fig.update_layout(
        scene={"xaxis_title": f"x ({length})", "yaxis_title": f"y ({length})",
               "zaxis_title": f"z ({length})", "aspectmode": "data"},
        margin={"l": 0, "r": 0, "t": 30, "b": 0}, height=640,
        legend={"x": 0, "y": 1})
    return fig.to_html(full_html=False, include_plotlyjs=True, div_id="interactive-view",
                       config={"displaylogo": False})


# --- sections ----------------------------------------------------------------------------------

def _describe_tolerances(ctx: ReportContext) -> str:
    sources = {k.field for k in ctx.design.source_kinds}
    vals = {k: np.asarray(v) for k, v in ctx.meta["tolerances"].items() if k in sources}
    length = ctx.units["length"]
    maxima = {float(v.max()) for v in vals.values()}
    if len(maxima) == 1 and all(v.min() == v.max() for v in vals.values()):
        return f"every error source within ±{num(maxima.pop())} {length}"
    return "; ".join(f"{TOLERANCE_NAMES.get(k, k)} ±{num(v.max())} {length}"
                     for k, v in vals.items() if v.max() > 0)


def _headline(ctx: ReportContext) -> str:
    t, d = ctx.table, ctx.display
    worst = t.loc[t["upper"].idxmax()]
    status = t["status"].value_counts().to_dict()
    words = {"exact": "exact (the worst case is known)", "certified": "certified with a gap",
             "nonlinear-unbounded": "without a proof for the real robot"}
    passed = margin = n_over = n_over_w = None
    if ctx.spec is not None:
        limit = ctx.spec / d.factor
        n_over = int((t["upper"] > limit).sum())
        n_over_w = int((t["lower"] > limit).sum())
        passed = n_over == 0
        margin = num(ctx.spec - worst["upper"] * d.factor)
    return render(
        "headline.html", target=ctx.meta["target"], design_name=ctx.meta["design"],
        description=_description(ctx), worst=d(worst["upper"]), worst_lower=d(worst["lower"]),
        unit=d.unit, spec=None if ctx.spec is None else num(ctx.spec), passed=passed,
        margin=margin, n_over=n_over, n_over_witnessed=n_over_w, poses=f"{len(t):,}",
        volume=num(ctx.meta["volume"]), length=ctx.units["length"],
        points=f"{len(ctx.points):,}", spacing=num(ctx.meta["spacing"]),
        orientations=int(t["orientation"].nunique()), cone=num(ctx.meta["cone_deg"]),
        tolerances=_describe_tolerances(ctx),
        status=", ".join(f"{n:,} poses {words.get(k, k)}" for k, n in status.items()),
        gap=f"{t['relative_gap'].max():.1e}", model_words=MODEL_WORDS[model_of(t)],
        n_unbounded=int((t["status"] == "nonlinear-unbounded").sum()),
        region=_region_values(ctx))


MODEL_WORDS = {"first-order": "the first-order model", "nonlinear": "the real robot"}
"""How the report and the command line name the model a table certifies."""


def _region_values(ctx: ReportContext) -> dict | None:
    """The continuous-workspace result of ``certify --continuous`` as shown, or None."""
    r = ctx.table.attrs.get("region")
    if not r:
        return None
    d = ctx.display

    def shown(v):
        return "unbounded" if v is None else d(v)

    words = {"converged": "the requested gap is met",
             "budget": "partial: the cell budget was spent first", "empty": "nothing proved inside"}
    return {"upper": shown(r["upper"]), "lower": shown(r["lower"]),
            "gap": "-" if r["gap"] is None else f"{100 * r['gap']:.3g} %",
            "rel_gap": f"{100 * r['rel_gap']:.3g} %", "status": words.get(r["status"], r["status"]),
            "v_in": num(r["volume_inside"]), "v_out": num(r["volume_outside"]),
            "cone": num(r["cone_deg"]), "cells": f"{r['cells_evaluated']:,}",
            "seconds": f"{r['seconds']:.1f}",
            "worst": ", ".join(num(v) for v in r["worst_position"]),
            "tilt": f"{r['worst_tilt_deg']:.1f}",
            "counts": ", ".join(f"{k} {v:,}" for k, v in r["counts"].items()),
            "model": MODEL_WORDS.get(r.get("model", "first-order"), "the first-order model"),
            "max_cond": None if r.get("max_cond") is None else f"{r['max_cond']:g}"}


REGION_COLOURS = {"inside": "#3b8c4a", "undecided": "#e0b040", "outside": "#d9d9d9"}
"""Fill colours of the cells in the report's figure of the continuous workspace."""


def _region(ctx: ReportContext) -> str:
    """The cells of ``certify --continuous`` at a cross-section (empty without them)."""
    values = _region_values(ctx)
    if values is None:
        return ""
    r = ctx.table.attrs["region"]
    sec = r["section"]
    plt = _plt()
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(6.2, 5.0))
    boxes = np.asarray(sec["boxes"], dtype=float).reshape(-1, 4)
    status = np.asarray(sec["status"])
    for name in ("outside", "undecided", "inside"):
        for a0, a1, b0, b1 in boxes[status == name]:
            ax.add_patch(Rectangle((a0, b0), a1 - a0, b1 - b0, facecolor=REGION_COLOURS[name],
                                   edgecolor="white", linewidth=0.2))
    keep = boxes[status != "outside"] if (status != "outside").any() else boxes
    if len(keep):
        ax.set_xlim(keep[:, 0].min(), keep[:, 1].max())
        ax.set_ylim(keep[:, 2].min(), keep[:, 3].max())
    a, b = [c for c in "xyz" if c != sec["axis"]]
    length = ctx.units["length"]
    ax.set_xlabel(f"{a} ({length})"), ax.set_ylabel(f"{b} ({length})")
    ax.set_aspect("equal")
    ax.legend(handles=[Rectangle((0, 0), 1, 1, color=c) for c in REGION_COLOURS.values()],
              labels=[f"proved {k}" if k != "undecided" else k for k in REGION_COLOURS],
              loc="upper right", fontsize=8)
    fig.tight_layout()
    return render("region.html", axis=sec["axis"], value=num(sec["value"]), length=length,
                  unit=ctx.display.unit, figure=_png(fig), v_grid=num(ctx.meta["volume"]),
                  **values)


def _description(ctx: ReportContext) -> str:
    text = ctx.provenance.get("description")
    return text if isinstance(text, str) else ""


def _design(ctx: ReportContext) -> str:
    d, length = ctx.design, ctx.units["length"]
    g = design_geometry(d)
    kind = "A guideway hexapod (fixed struts on sliders along rails)" if "rails" in g else \
        "A Gough-Stewart platform (six extensible struts)"
    params = [("name", d.name), ("type", d.file_type), ("length unit", length)]
    if hasattr(d, "l_min"):
        params.append(("strut stroke", f"{num(d.l_min)} to {num(d.l_max)} {length}"))
    if hasattr(d, "strut_length"):
        params.append(("strut length (fixed)", f"{num(d.strut_length)} {length}"))
    params.append(("joint cone", "unlimited" if d.joint_cone_deg is None
                   else f"{num(d.joint_cone_deg)}° ({d.joint_axes} joint axes)"))
    params.append(("size (largest base radius)", f"{num(d.size)} {length}"))
    groups = [gr for gr in d.platform_joint_groups if len(gr) > 1]
    if groups:
        params.append(("shared platform joints", ", ".join(
            "struts " + " and ".join(str(i + 1) for i in gr) for gr in groups)))

    def xyz(v):
        return ", ".join(num(c) for c in v)

    if "rails" in g:
        header = [f"rail start ({length})", f"rail end ({length})",
                  f"platform joint a_i ({length}, platform frame)"]
        joints: list[tuple] = [(i + 1, xyz(d.rail_start[i]), xyz(d.rail_end[i]),
                                xyz(d.platform_joints[i])) for i in range(6)]
    else:
        header = [f"base joint b_i ({length})", f"platform joint a_i ({length}, platform frame)"]
        joints = [(i + 1, xyz(d.base_joints[i]), xyz(d.platform_joints[i])) for i in range(6)]
    return render("design.html", kind=kind, home=xyz(g["tool"]), length=length,
                  drawing=_drawing(d, length), parameters=params, joint_header=header,
                  joints=joints)


def _tolerances(ctx: ReportContext) -> str:
    sources = {k.field for k in ctx.design.source_kinds}
    rows = []
    for k, v in ctx.meta["tolerances"].items():
        v = np.asarray(v)
        value = num(v.max()) + ("" if v.min() == v.max() else f" (smallest ±{num(v.min())})")
        rows.append((TOLERANCE_NAMES.get(k, k), value,
                     "" if k in sources else "not an error source of this design"))
    return render("tolerances.html", rows=rows, length=ctx.units["length"])


def _summary(ctx: ReportContext) -> str:
    s = summarize(ctx.table)
    names = {"lower": "witnessed (lower bound)", "upper": "certified (upper bound)"}
    rows = [(names[k], [ctx.display(s.loc[k, c]) for c in ("avg", "min", "max", "stdev")])
            for k in ("lower", "upper")]
    worst = [ctx.display(ctx.table[k].max()) for k in ("lower", "upper")]
    return render("summary.html", header=["mean", "smallest", "largest", "std. deviation",
                                          "worst single pose"],
                  rows=[(n, v + [w]) for (n, v), w in zip(rows, worst)],
                  unit=ctx.display.unit, orientations=int(ctx.table["orientation"].nunique()))


def _figures(ctx: ReportContext) -> str:
    label = "error, mean over orientations"
    sections = _section_figure(ctx, ["lower_mean", "upper_mean"],
                               ["witnessed (lower bound)", "certified (upper bound)"], label)
    gap = _section_figure(ctx, ["gap_max"], ["largest gap, certified − witnessed"], "gap")
    return render("figures.html", sections=sections, gap=gap, histogram=_histogram(ctx))


def _interactive(ctx: ReportContext) -> str:
    return render("interactive.html", figure=interactive_figure(ctx))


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
        labels = prob.labels or tuple(f"x[{j}]" for j in range(prob.n))
        for j in np.argsort(-c)[:12]:
            rows.append((labels[j], cert.witness[j], c[j]))
    return row, cert, rows


def _worst_pose(ctx: ReportContext) -> str:
    row, cert, witness = _worst(ctx)
    d = ctx.display
    return render(
        "worst_pose.html", x=num(row["x"]), y=num(row["y"]), z=num(row["z"]),
        length=ctx.units["length"], tilt=f"{row['tilt_deg']:.1f}",
        azimuth=f"{row['azimuth_deg']:.1f}", spin=f"{row['spin_deg']:.1f}",
        cond=num(row["cond_J"], 3), lower=d(cert.lower, 6), upper=d(cert.upper, 6), unit=d.unit,
        status=cert.status,
        witness=[(readable(lab), ("+" if x >= 0 else "−") + num(abs(x)), d(c))
                 for lab, x, c in witness])


def _assumptions(ctx: ReportContext) -> str:
    meta = ctx.meta
    return render("assumptions.html", target=meta["target"], length=ctx.units["length"],
                  nonlinear=model_of(ctx.table) == "nonlinear",
                  pose_boxes=f"{meta['pose_boxes']:,}" if meta.get("pose_boxes") else "",
                  box_gap=f"{meta['pose_box_gap']:.0%}" if "pose_box_gap" in meta else "",
                  linear_limit=num(2e-4 * ctx.design.size, 2), spacing=num(ctx.meta["spacing"]),
                  cone=num(ctx.meta["cone_deg"]))


def _provenance(ctx: ReportContext) -> str:
    prov, meta = ctx.provenance, ctx.meta
    rows = [("hexcert", meta.get("hexcert", "")), ("run identity", ctx.table.attrs.get("run_id", ""))]
    if prov.get("command"):
        rows.append(("command", prov["command"]))
    if prov.get("date"):
        rows.append(("date", prov["date"]))
    for k, v in (prov.get("inputs_sha256") or {}).items():
        rows.append((f"SHA-256 of the {k}", v))
    if ctx.table.attrs.get("rows_sha256"):
        rows.append(("SHA-256 of the rows", ctx.table.attrs["rows_sha256"]))
    rows.append(("method", meta.get("method", "")))
    if meta.get("pose_boxes"):
        rows.append(("pose boxes", f"up to {meta['pose_boxes']:,} box tests a pose"))
    versions = prov.get("versions") or {}
    if versions:
        rows.append(("versions", ", ".join(f"{k} {v}" for k, v in versions.items())))
    return render("provenance.html", rows=rows)


def _budget(ctx: ReportContext) -> str:
    """The tolerance budget (a bar chart of each field's share of the worst case, at the worst
    pose and on average over the map) and, when the run has it, the statistical view."""
    from .budget import SHARE_COLUMNS, budget_table

    if not all(c in ctx.table.columns for c in SHARE_COLUMNS):
        return ""
    plt = _plt()
    b = budget_table(ctx.design, ctx.tolerances, ctx.table, ctx.meta["target"])
    names = [readable_field(f) for f in b.index]
    fig, ax = plt.subplots(figsize=(7, 0.5 * len(b) + 1.2))
    y = np.arange(len(b))
    ax.barh(y - 0.2, b["share"], 0.4, label="at the worst pose", color="#3b6ea8")
    ax.barh(y + 0.2, b["mean_share"], 0.4, label="mean over the map", color="#c9c36a")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.set_xlabel("share of the certified worst case (at its witness)")
    ax.legend()
    fig.tight_layout()
    header = [c.replace("_", " ") for c in b.columns]
    rows = [(n, [num(v) if isinstance(v, float) else str(v) for v in r])
            for n, r in zip(names, b.itertuples(index=False))]
    return render("budget.html", chart=_png(fig), header=header, rows=rows,
                  length=ctx.units["length"], unit=ctx.display.unit, stats=_statistics(ctx),
                  note=b.attrs.get("sensitivity_note", ""),
                  nonlinear=model_of(ctx.table) == "nonlinear")


def readable_field(field: str) -> str:
    """``base_joint_centre`` → ``base joint centre``."""
    return field.replace("_", " ")


def _statistics(ctx: ReportContext) -> dict | None:
    """The statistical view's rows, in the unit shown, or None when the run has none."""
    stats = ctx.meta.get("statistics")
    t = ctx.table
    if not stats or "rms" not in t.columns:
        return None
    d = ctx.display
    law = ("independent, uniform on their boxes" if stats["distribution"] == "uniform"
           else f"independent, normal with ±t = {num(stats['sigma_factor'])} σ")
    rows = [("certified worst case (upper)", d(t["upper"].mean()), d(t["upper"].max()), ""),
            ("RMS error (closed form)", d(t["rms"].mean()), d(t["rms"].max()), "exact"),
            ("95 % quantile", d(t["q95"].mean()), d(t["q95"].max()),
             "± " + d(t["q95_err"].max())),
            ("99.73 % quantile", d(t["q9973"].mean()), d(t["q9973"].max()),
             "± " + d(t["q9973_err"].max()))]
    if "p_exceed" in t.columns:
        rows.append((f"chance that the error exceeds {d(stats['spec'])} {d.unit}",
                     num(t["p_exceed"].mean()), num(t["p_exceed"].max()),
                     "≤ " + num(t["p_exceed_hi"].max())))
    return {"law": law, "samples": stats["samples"], "rows": rows,
            "confidence": num(100 * stats["confidence"])}


SECTIONS: list[Section] = [_headline, _region, _design, _interactive, _tolerances, _summary, _figures,
                           _worst_pose, _budget, _assumptions, _provenance]
"""The report's sections in order: each renders its template from the :class:`ReportContext`;
a new section is one function (and its template) added here."""


def _style() -> str:
    from importlib import resources

    return (resources.files("hexcert") / "templates" / "report.css").read_text(encoding="utf-8")


def context(result_path, spec: float | None = None,
            angle_unit: str | None = None) -> ReportContext:
    """The :class:`ReportContext` of the result table at ``result_path`` (read and verified
    by :func:`hexcert.store.read_table`); see :func:`context_of`."""
    result_path = Path(result_path)
    table = read_table(result_path)
    if "config" not in table.attrs or "volume" not in table.attrs:
        raise InputError(f"{result_path}: carries no run configuration (not a table written "
                         "by hexcert certify)")
    if not len(table):
        raise InputError(f"{result_path}: the table is empty (empty workspace)")
    return context_of(table, spec, angle_unit)


def context_of(table, spec: float | None = None,
               angle_unit: str | None = None) -> ReportContext:
    """The :class:`ReportContext` of a certified table (``attrs`` as
    :func:`hexcert.certify_workspace` sets them); ``spec`` and ``angle_unit`` default to those
    stored with the run (``certify --spec``, ``--angle-unit``)."""
    meta = dict(table.attrs["config"], volume=table.attrs["volume"])
    design = designs.from_dict(tomllib.loads(meta["design_toml"]), meta["design"])
    from .tables import units_of

    units = table.attrs.get("units") or units_of(design, meta["target"])
    prov = table.attrs.get("provenance") or {}
    spec = prov.get("spec") if spec is None else spec
    display = Display.of(units, angle_unit or prov.get("angle_unit"))
    tol = Tolerances(**{k: np.array(v) for k, v in meta["tolerances"].items()})
    return ReportContext(meta, table, per_point(table), design, tol, display, units, prov,
                         None if spec is None else float(spec))


def write_report(result_path, out_path, spec: float | None = None,
                 angle_unit: str | None = None) -> ReportContext:
    """Write the HTML report of the result table at ``result_path``; the run's configuration
    comes from the table file itself (:func:`hexcert.store.read_table`, which also verifies its
    rows), never from a file beside it. ``spec``: the largest acceptable error, in the unit
    the report shows (the design's length unit, or ``angle_unit`` for orientation errors).
    Returns the context the report was made from."""
    ctx = context(result_path, spec, angle_unit)
    doc = render("report.html", title=ctx.meta["design"], style=_style(),
                 sections=[section(ctx) for section in SECTIONS])
    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".tmp")
    tmp.write_text(doc, encoding="utf-8")
    tmp.replace(out_path)
    return ctx


def summary(ctx: ReportContext) -> dict:
    """The run's outcome as plain data (``--json``): worst case, verdict, statistics, units."""
    t, d = ctx.table, ctx.display
    worst = t.loc[t["upper"].idxmax()]
    s = summarize(t)
    out = {"design": ctx.meta["design"], "target": ctx.meta["target"], "unit": d.unit,
           "length_unit": ctx.units["length"],
           "worst_upper": float(worst["upper"] * d.factor),
           "worst_lower": float(t["lower"].max() * d.factor),
           "worst_pose": {k: float(worst[k]) for k in ("x", "y", "z", "tilt_deg",
                                                       "azimuth_deg", "spin_deg")},
           "volume": float(ctx.meta["volume"]), "points": int(len(ctx.points)),
           "poses": int(len(t)), "status": {k: int(v) for k, v in
                                            t["status"].value_counts().items()},
           "max_relative_gap": float(t["relative_gap"].max()),
           "model": model_of(t),
           "per_point_mean": {k: {c: float(s.loc[k, c] * d.factor) for c in s.columns}
                              for k in s.index},
           "spec": ctx.spec,
           "passed": None if ctx.spec is None else bool(worst["upper"] * d.factor <= ctx.spec),
           "run_id": t.attrs.get("run_id")}
    return out


CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")
"""Browser binaries tried, in order, for ``--pdf``."""
PDF_TIMEOUT = 120.0
"""Seconds given to headless Chromium to print a report."""


def chromium() -> str | None:
    """The path of a Chromium binary, or ``None``."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def write_pdf(html_path, pdf_path) -> None:
    """Print the report at ``html_path`` to ``pdf_path`` with headless Chromium (its print
    CSS hides the interactive view)."""
    exe = chromium()
    if exe is None:
        raise InputError("--pdf needs Chromium (apt-get install chromium); none found on PATH")
    with tempfile.TemporaryDirectory() as profile:
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
               "--disable-background-networking", f"--user-data-dir={profile}",
               "--no-pdf-header-footer", f"--print-to-pdf={os.path.abspath(pdf_path)}",
               Path(html_path).resolve().as_uri()]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=PDF_TIMEOUT)
    if proc.returncode != 0 or not Path(pdf_path).is_file():
        raise RuntimeError(f"chromium could not print {html_path} (exit {proc.returncode}): "
                           f"{proc.stderr.strip()[-300:]}")
