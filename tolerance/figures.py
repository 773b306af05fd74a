"""The report's figures: matplotlib (Agg) drawn to inline SVG, from the JSON
result's values only.

Deterministic: no date in the metadata, ids made from the figure's own id
(svg.hashsalt, then prefixed so that figures in one page never share one),
text kept as text (smaller, searchable, read by the tests).
"""
from __future__ import annotations

import io
import re

import numpy as np

BLUE, ORANGE, GREY, RED, GREEN = "#1f5fa8", "#d4631c", "#9a9a9a", "#b3261e", "#2e7d32"
WIDTH = 7.0          # inches; the page scales the SVG down, never up past its width


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def to_svg(fig, fid: str) -> str:
    """The figure as an <svg> element whose ids all start with `fid`."""
    import matplotlib
    plt = _plt()
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": fid, "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    plt.close(fig)
    svg = buf.getvalue()
    svg = svg[svg.index("<svg"):]
    svg = re.sub(r'\bid="', f'id="{fid}-', svg)
    svg = re.sub(r'url\(#', f'url(#{fid}-', svg)
    return re.sub(r'href="#', f'href="#{fid}-', svg)


def _fig(h=2.8, w=WIDTH, **kw):
    plt = _plt()
    with _style():
        return plt.subplots(figsize=(w, h), **kw)


def _style():
    import matplotlib
    return matplotlib.rc_context({"font.size": 8, "axes.titlesize": 8.5, "axes.labelsize": 8,
                                  "legend.fontsize": 7, "xtick.labelsize": 7,
                                  "ytick.labelsize": 7, "axes.spines.top": False,
                                  "axes.spines.right": False})


# -- the design ------------------------------------------------------------------------
def arm_drawing(nominal: dict, fid: str, tool_points_mm=None) -> str:
    """The nominal arm at the reference configuration: a 3-D projection and the
    view from above; joint origins with their axes, the tool point, the
    mounting frame's triad; the workspace poses' tool points from above."""
    plt = _plt()
    frames = nominal["frames"]
    P = np.array([f["origin_mm"] for f in frames], dtype=float)
    span = float(np.ptp(P, axis=0).max()) or 1.0
    with _style():
        fig = plt.figure(figsize=(WIDTH, 3.4))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        top = fig.add_subplot(1, 2, 2)
    ax.plot(P[:, 0], P[:, 1], P[:, 2], "-", color=GREY, lw=2.5, solid_capstyle="round")
    for f in frames[1:-1]:
        o = np.array(f["origin_mm"])
        a = np.array(f["joint_axis"]) * 0.12 * span
        ax.plot(*np.c_[o - a, o + a], color=BLUE, lw=1.6)
        ax.scatter(*o, color=BLUE, s=14, depthshade=False)
        ax.text(*(o + 0.03 * span), f["name"], fontsize=7, color=BLUE)
    tool = P[-1]
    ax.scatter(*tool, color=ORANGE, s=30, marker="*", depthshade=False)
    ax.text(*(tool + 0.03 * span), "tool point", fontsize=7, color=ORANGE)
    used = [(u["name"], np.asarray(u["origin_mm"], dtype=float)) for u in nominal.get("tools", ())]
    for name, o in used:
        ax.plot(*np.c_[tool, o], color=ORANGE, lw=1, ls=":")
        ax.scatter(*o, color=ORANGE, s=18, marker="^", depthshade=False)
        ax.text(*(o - 0.06 * span), name, fontsize=6.5, color=ORANGE)
    for k, c in enumerate(("#c0392b", "#27ae60", "#2c3e8f")):    # the mounting frame x, y, z
        e = np.zeros(3)
        e[k] = 0.15 * span
        ax.plot([0, e[0]], [0, e[1]], [0, e[2]], color=c, lw=1.2)
    lo, hi = P.min(axis=0), P.max(axis=0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1.0) * 1.1
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(max(0.0, mid[2] - half) if lo[2] >= 0 else mid[2] - half,
                max(0.0, mid[2] - half) + 2 * half if lo[2] >= 0 else mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-60)
    ax.set_xlabel("x [mm]", labelpad=-2)
    ax.set_ylabel("y [mm]", labelpad=-2)
    ax.set_zlabel("z [mm]", labelpad=-2)
    ax.tick_params(labelsize=6, pad=0)
    ax.set_title("reference configuration (3-D)")
    if tool_points_mm is not None and len(tool_points_mm):
        W = np.asarray(tool_points_mm, dtype=float)
        top.scatter(W[:, 0], W[:, 1], s=3, color="#cccccc", label="tool point at the poses")
    top.plot(P[:, 0], P[:, 1], "-", color=GREY, lw=2.5)
    top.scatter(P[1:-1, 0], P[1:-1, 1], color=BLUE, s=14, zorder=3, label="joint origins")
    top.scatter([tool[0]], [tool[1]], color=ORANGE, marker="*", s=40, zorder=3,
                label="tool point")
    if used:
        U = np.array([o for _, o in used])
        top.scatter(U[:, 0], U[:, 1], color=ORANGE, marker="^", s=18, zorder=3, label="used tools")
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x [mm]")
    top.set_ylabel("y [mm]")
    top.set_title("from above (mounting frame)")
    top.legend(loc="best", fontsize=6)
    fig.tight_layout()
    return to_svg(fig, fid)


# -- distributions -----------------------------------------------------------------------
def distribution(series, fid: str, spec_mm=None, xlabel="robot metric [mm]") -> str:
    """Histogram and empirical CDF of one or more populations (`series`: list of
    (label, distribution summary, colour)), with the spec line."""
    fig, (h, c) = _fig(2.8, ncols=2)
    for label, dist, colour in series:
        edges = np.asarray(dist["histogram"]["edges_mm"], dtype=float)
        counts = np.asarray(dist["histogram"]["counts"], dtype=float)
        share = counts / max(counts.sum(), 1.0)
        h.stairs(share, edges, fill=True, alpha=0.45, color=colour, label=label)
        q = np.asarray(dist["quantiles_mm"], dtype=float)
        c.plot(q, np.linspace(0, 1, q.size), color=colour, label=label)
    for ax in (h, c):
        if spec_mm is not None:
            ax.axvline(spec_mm, color=RED, ls="--", lw=1, label=f"spec {spec_mm:g} mm")
        ax.set_xlabel(xlabel)
    h.set_ylabel("share of the robots")
    c.set_ylabel("share of the robots at or below")
    c.set_ylim(0, 1.02)
    h.legend(loc="upper right")
    fig.tight_layout()
    return to_svg(fig, fid)


# -- workspace -----------------------------------------------------------------------------
def workspace_map(tool_mm, rms_mm, fid: str, label="RMS position error [mm]") -> str:
    """A value at each pose (by default the RMS error over the robots), placed
    at the pose's reach (distance from the mounting z axis) and height."""
    T = np.asarray(tool_mm, dtype=float)
    v = np.asarray(rms_mm, dtype=float)
    reach = np.hypot(T[:, 0], T[:, 1])
    fig, ax = _fig(3.0, w=5.6)
    order = np.argsort(v)                      # the worst poses drawn last, on top
    sc = ax.scatter(reach[order], T[order, 2], c=v[order], cmap="viridis", s=14)
    cb = fig.colorbar(sc, ax=ax)
    cb.set_label(label)
    ax.set_xlabel("reach: distance from the mounting z axis [mm]")
    ax.set_ylabel("height z [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    return to_svg(fig, fid)


def per_pose(mc_rms, an_rms, mx, fid: str) -> str:
    """Per-pose RMS, Monte Carlo against first order, and the largest error."""
    mc, an, mx = (np.asarray(a, dtype=float) for a in (mc_rms, an_rms, mx))
    order = np.argsort(mc)
    x = np.arange(mc.size)
    fig, ax = _fig(2.6)
    ax.plot(x, mx[order], ".", ms=3, color="#bbbbbb", label="largest over robots")
    ax.plot(x, mc[order], "-", color=BLUE, label="RMS over robots (Monte Carlo)")
    ax.plot(x, an[order], "--", color=ORANGE, label="RMS, first order")
    ax.set_xlabel("workspace pose (sorted by Monte-Carlo RMS)")
    ax.set_ylabel("position error [mm]")
    ax.legend(loc="upper left")
    fig.tight_layout()
    return to_svg(fig, fid)


def error_with_band(values_mm, std_mm, fid: str, spec_mm=None, k: float = 1.96,
                    ylabel="position error [mm]") -> str:
    """One robot's error at each pose, sorted, with its ±k·std band (the
    uncertainty of the model that predicts it) and the spec line."""
    v, s = np.asarray(values_mm, dtype=float), np.asarray(std_mm, dtype=float)
    order = np.argsort(v, kind="stable")
    x = np.arange(v.size)
    fig, ax = _fig(2.6)
    ax.fill_between(x, (v - k * s)[order], (v + k * s)[order], color=BLUE, alpha=0.25, lw=0,
                    label=f"± {k:g} × prediction std")
    ax.plot(x, v[order], "-", color=BLUE, label="deviation from the nominal model")
    if spec_mm is not None:
        ax.axhline(spec_mm, color=RED, ls="--", lw=1, label=f"spec {spec_mm:g} mm")
    ax.set_xlabel("workspace pose (sorted by deviation)")
    ax.set_ylabel(ylabel)
    ax.legend(loc="upper left")
    fig.tight_layout()
    return to_svg(fig, fid)


# -- contributors ---------------------------------------------------------------------------
def pareto(names, shares, fid: str, top: int = 15, ylabel="share of the mean-square error") -> str:
    """Bars of the largest shares, the rest as one bar, with the cumulative share."""
    names, shares = list(names), np.asarray(shares, dtype=float)
    order = np.argsort(-shares, kind="stable")
    names, shares = [names[i] for i in order], shares[order]
    if len(shares) > top:
        names = names[:top] + [f"{len(shares) - top} others"]
        shares = np.r_[shares[:top], shares[top:].sum()]
    x = np.arange(len(shares))
    fig, ax = _fig(3.0)
    ax.bar(x, 100 * shares, color=BLUE)
    ax2 = ax.twinx()
    ax2.plot(x, 100 * np.cumsum(shares), "-o", ms=3, color=ORANGE)
    ax2.set_ylim(0, 105)
    ax2.set_ylabel("cumulative [%]", color=ORANGE)
    ax2.spines["right"].set_visible(True)
    ax.set_xticks(x, names, rotation=50, ha="right", fontsize=6.5)
    ax.set_ylabel(ylabel + " [%]")
    fig.tight_layout()
    return to_svg(fig, fid)


def sobol(rows, fid: str, top: int = 15) -> str:
    """S1 and ST with their 95 % intervals, largest ST first."""
    rows = sorted(rows, key=lambda r: -((r.get("ST") if r.get("ST") is not None else r.get("S1"))
                                        or 0.0))[:top]
    y = np.arange(len(rows))[::-1]
    fig, ax = _fig(0.6 + 0.2 * len(rows))
    for off, key, colour in ((0.18, "S1", BLUE), (-0.18, "ST", ORANGE)):
        vals = np.array([np.nan if r.get(key) is None else r[key] for r in rows], dtype=float)
        if np.all(np.isnan(vals)):
            continue
        err = np.array([0.0 if r.get(f"{key}_conf") is None else r[f"{key}_conf"] for r in rows])
        ax.barh(y + off, vals, height=0.34, xerr=err, color=colour, label=key,
                error_kw={"elinewidth": 0.8, "capsize": 1.5})
    ax.set_yticks(y, [r["name"] for r in rows], fontsize=6.5)
    ax.axvline(0, color="#444", lw=0.6)
    ax.set_xlabel("Sobol index (bars: 95 % interval)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    return to_svg(fig, fid)


# -- general ----------------------------------------------------------------------------------
def hbars(labels, values, fid: str, xlabel: str, low=None, high=None, ref=None,
          colours=None, mark=None, logx=False) -> str:
    """Horizontal bars in the given order, top first, with optional intervals
    (low, high; an open end drawn to the bar), a reference line (dashed) and a
    mark (dotted); a log axis when asked and the values span a decade."""
    v = np.asarray(values, dtype=float)
    y = np.arange(v.size)[::-1]
    fig, ax = _fig(0.7 + 0.22 * v.size)
    xerr = None
    if low is not None and high is not None:
        lo = np.asarray([np.nan if a is None else a for a in low], dtype=float)
        hi = np.asarray([np.nan if a is None else a for a in high], dtype=float)
        xerr = np.nan_to_num(np.vstack([v - lo, hi - v]), nan=0.0).clip(min=0.0)
    log = logx and np.all(v > 0) and v.max() > 10 * v.min()
    if log:
        ax.set_xscale("log")
        if xerr is not None:
            xerr[0] = np.minimum(xerr[0], 0.999 * v)
    ax.barh(y, v, color=colours or BLUE, xerr=xerr, error_kw={"elinewidth": 0.8, "capsize": 2})
    if ref is not None:
        ax.axvline(ref, color=RED, ls="--", lw=1)
    if mark is not None:
        ax.axvline(mark, color="#444", ls=":", lw=1)
    if not log:
        ax.axvline(0, color="#444", lw=0.6)
    ax.set_yticks(y, list(labels), fontsize=6.5)
    ax.set_xlabel(xlabel)
    fig.tight_layout()
    return to_svg(fig, fid)


def curves(series, fid: str, xlabel: str, ylabel: str, logx=False, ref=None,
           categories=None) -> str:
    """Lines (label, xs, ys[, dashed[, colour]]) on one axis; with
    `categories` the xs are their positions 0 … k−1, labelled by them."""
    fig, ax = _fig(2.6, w=5.0)
    for k, (label, xs, ys, *style) in enumerate(series):
        dashed = bool(style and style[0])
        colour = style[1] if len(style) > 1 else (BLUE, ORANGE, GREEN, GREY)[k % 4]
        ax.plot(xs, ys, "--o" if dashed else "-o", ms=3, label=label, color=colour,
                alpha=0.6 if dashed else 1.0)
    if ref is not None:
        ax.axhline(ref, color=RED, ls="--", lw=1, label=f"promise {ref:g} mm")
    if logx and categories is None:
        ax.set_xscale("log")
        xs = sorted({float(x) for _, x_, *_ in series for x in x_})
        ax.set_xticks(xs, [f"{x:g}" for x in xs], minor=False)      # the studied values
        ax.minorticks_off()
    if categories is not None:
        ax.set_xticks(range(len(categories)), list(categories), fontsize=6.5,
                      rotation=15 if max(map(len, categories)) > 14 else 0)
        ax.set_xlim(-0.4, len(categories) - 0.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=6.5)
    fig.tight_layout()
    return to_svg(fig, fid)


def index_panels(rows, indices, fid: str, ylabel: str, titles=None) -> str:
    """One small panel per index: each row's value of it (x, log when it spans
    a decade) against its `after_rms_mm` (y)."""
    fig, axes = _fig(2.3, ncols=len(indices), sharey=True)
    axes = np.atleast_1d(axes)
    y = np.array([r["after_rms_mm"] for r in rows], dtype=float)
    for ax, name in zip(axes, indices):
        x = np.array([r[name] for r in rows], dtype=float)
        ax.plot(x, y, "o", ms=3, color=BLUE)
        if np.all(x > 0) and x.max() > 10 * x.min():
            ax.set_xscale("log")
        ax.set_xlabel(f"{name} [–]")
        ax.set_title((titles or {}).get(name, name), fontsize=7)
        ax.tick_params(axis="x", labelsize=6)
    axes[0].set_ylabel(ylabel)
    fig.tight_layout()
    return to_svg(fig, fid)


def residuals(values_mm, fid: str, flagged=(), ylabel="residual [mm]") -> str:
    """One bar per measurement, the outlying ones in red."""
    v = np.asarray(values_mm, dtype=float)
    flagged = set(int(i) for i in flagged)
    fig, ax = _fig(2.4)
    ax.bar(np.arange(v.size), v, color=[RED if i in flagged else BLUE for i in range(v.size)],
           width=0.8)
    ax.set_xlabel("measurement (in the file's order)")
    ax.set_ylabel(ylabel)
    fig.tight_layout()
    return to_svg(fig, fid)


def band_strips(names, values, fid: str, xlabel: str) -> str:
    """One row per parameter: each robot's value as a dot (values: list of
    lists, in units of the design's half-band), the band as the ±1 lines."""
    y = np.arange(len(names))[::-1]
    fig, ax = _fig(0.7 + 0.2 * len(names))
    for yi, vals in zip(y, values):
        v = np.asarray(vals, dtype=float)
        ax.plot(v, np.full(v.size, yi), "o", ms=2.5, color=BLUE, alpha=0.6)
    for edge in (-1.0, 1.0):
        ax.axvline(edge, color=RED, ls="--", lw=1)
    ax.axvline(0, color="#444", lw=0.6)
    ax.set_yticks(y, list(names), fontsize=6.5)
    ax.set_xlabel(xlabel)
    fig.tight_layout()
    return to_svg(fig, fid)
