"""The pictures and the HTML page of a forecast.

``report.png``: banners (outside the fitted range, synthetic machine functions, borrowed
material functions), PSD along the line, pressure and velocity profiles with the segments named
(bends, risers, downcomers) and, when the summary has ``result.segments``, a table of the
breakage per bend. :func:`draw_extras` adds ``report_3d.png`` and ``line.vtm``
(:mod:`predictor.scene3d`) and ``report.html`` (:mod:`predictor.report_html`).
"""
from __future__ import annotations

import json
import shutil
import sys
import textwrap
from pathlib import Path

import numpy as np

RED, ORANGE = "#b00020", "#b35900"


def banners(summary: dict) -> list[tuple[str, str]]:
    """(colour, text) of the warnings a reader must see first: conditions outside the machine
    functions' fitted range, synthetic machine functions, borrowed material functions."""
    mf = summary.get("machine_functions") or {}
    out = []
    oor = list(mf.get("out_of_range") or [])
    if oor:
        out.append((RED, "OUTSIDE THE FITTED RANGE of the machine functions (extrapolated): " + "; ".join(oor)))
    if mf.get("synthetic"):
        out.append((RED, "ILLUSTRATIVE: the machine functions are synthetic, not fitted from CFD-DEM"))
    borrowed = borrowed_functions(summary)
    if borrowed:
        out.append((ORANGE, "Borrowed material data: " + ", ".join(borrowed)
                    + " taken from another material or source, not measured on this one"))
    return out


def borrowed_functions(summary: dict) -> list[str]:
    """Names of the material's functions (or the material block) the summary marks as borrowed:
    ``material_origin`` ({function: origin}, as ``predictor run`` writes it; also ``material.origins``
    with origin strings or {origin: ...}, or ``material.origin``); none if the summary records no origins."""
    mat = summary.get("material")
    origins = summary.get("material_origin", summary.get("material_origins"))
    if isinstance(mat, dict):
        if str(mat.get("origin", "")).lower() == "borrowed":
            return [f"material {mat.get('name', '')}".strip()]
        origins = mat.get("origins", origins)
    if not isinstance(origins, dict):
        return []
    names = []
    for fn, o in origins.items():
        o = o.get("origin") if isinstance(o, dict) else o
        if str(o).lower() == "borrowed":
            names.append(str(fn))
    return names


def segment_spans(layout) -> list[dict]:
    """Each segment of the layout: index, s_start_m, s_end_m, kind, label (``bend k (X deg)``,
    ``riser``, ``downcomer``, ``inclined``, ``horizontal``) and bend_number."""
    cl = layout.centreline()
    out, k = [], 0
    for g in cl.segments:
        rec = {"index": g.index, "s_start_m": g.s_start_m, "s_end_m": g.s_end_m, "kind": g.kind, "bend_number": None}
        if g.kind == "bend":
            k += 1
            rec.update(bend_number=k, label=f"bend {k} ({np.degrees(g.deflection_rad):.0f} deg)")
        else:
            tz = float(g.t_start[2])
            rec["label"] = ("riser" if tz > 0.97 else "downcomer" if tz < -0.97
                            else "inclined" if abs(tz) > 0.09 else "horizontal")
        out.append(rec)
    return out


def _mark_segments(axes, spans: list[dict]) -> None:
    """Shade bends and vertical legs on every axis; name them above the top axis. One line and one
    shading collection per axis (not an axvline and axvspan per segment: 6 artists per segment
    made the drawing and the layout of a 41-segment line cost about a second, issue #22)."""
    from matplotlib.collections import LineCollection, PolyCollection

    short = sum(sp["label"] != "horizontal" for sp in spans) > 8
    shaded = []
    for sp in spans:
        colour = {"bend": "#f4b183", "riser": "#9dc3e6", "downcomer": "#c5e0b4"}.get(
            "bend" if sp["kind"] == "bend" else sp["label"])
        if colour:
            shaded.append((sp["s_start_m"], sp["s_end_m"], colour))
    for a in axes:
        tr = a.get_xaxis_transform()   # x in m, y from 0 to 1 of the axis: as axvline / axvspan
        a.add_collection(LineCollection([[(sp["s_start_m"], 0.0), (sp["s_start_m"], 1.0)] for sp in spans],
                                        colors="0.3", linewidths=0.5, linestyles=":", transform=tr, zorder=3),
                         autolim=False)
        if shaded:
            a.add_collection(PolyCollection([[(x0, 0.0), (x0, 1.0), (x1, 1.0), (x1, 0.0)] for x0, x1, _ in shaded],
                                            facecolors=[c for _, _, c in shaded], alpha=0.35, linewidths=0,
                                            edgecolors="none", transform=tr, zorder=0), autolim=False)
    for sp in spans:
        if sp["label"] == "horizontal":
            continue
        text = sp["label"].replace(" (", "\n(") if not short else (
            f"B{sp['bend_number']}" if sp["kind"] == "bend" else sp["label"][0].upper())
        axes[0].text(0.5 * (sp["s_start_m"] + sp["s_end_m"]), 1.01, text, transform=axes[0].get_xaxis_transform(),
                     ha="center", va="bottom", fontsize=7, color="#7f3f00" if sp["kind"] == "bend" else "#1f4e79")


def bend_rows(summary: dict) -> list[list[str]]:
    """Rows of the per-bend table from ``result.segments`` (empty if the summary has none)."""
    rows = []
    for seg in (summary.get("result") or {}).get("segments") or []:
        if seg.get("kind") != "bend":
            continue
        br = seg.get("breakage_rate") or {}
        rows.append([f"bend {seg.get('bend_number')}", f"{seg.get('deflection_deg', float('nan')):.0f}",
                     f"{seg.get('s_start_m', float('nan')):.2f}-{seg.get('s_end_m', float('nan')):.2f}",
                     _pct(br.get("mean"), br.get("ci95")), _num(seg.get("wall_impacts_per_particle")),
                     _num(seg.get("particle_impacts_per_particle")), _num(seg.get("mean_wall_impact_velocity_mps"))])
    return rows


BEND_COLUMNS = ["bend", "deflection (deg)", "s (m)", "breakage rate (%, 95 % CI)", "wall impacts / particle",
                "particle impacts / particle", "mean wall impact velocity (m/s)"]


def _num(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.3g}"


def _pct(mean, ci) -> str:
    if mean is None or not np.isfinite(mean):
        return "-"
    return f"{100 * mean:.2f}" + ("" if ci is None or not np.isfinite(ci) else f" +/- {100 * ci:.2f}")


def _layout_axes(fig, banner_lines: int, n_bend_rows: int):
    ratios = ([0.12 * banner_lines + 0.05] if banner_lines else []) + [3, 2, 2] + ([0.35 * (n_bend_rows + 1) + 0.2] if n_bend_rows else [])
    gs = fig.add_gridspec(len(ratios), 1, height_ratios=ratios)
    i = 0
    ban = None
    if banner_lines:
        ban, i = fig.add_subplot(gs[0]), 1
        ban.axis("off")
    axes = [fig.add_subplot(gs[i])]
    axes += [fig.add_subplot(gs[i + k], sharex=axes[0]) for k in (1, 2)]
    tab = fig.add_subplot(gs[i + 3]) if n_bend_rows else None
    if tab is not None:
        tab.axis("off")
    return ban, axes, tab


BANNER_WIDTH, BANNER_MAX_LINES = 125, 4


def banner_lines(items: list[tuple[str, str]]) -> list[tuple[str, list[str]]]:
    """Each banner wrapped for the PNG, at most BANNER_MAX_LINES lines (the full text is in
    report.html and summary.json)."""
    out = []
    for colour, text in items:
        lines = textwrap.wrap(text, BANNER_WIDTH)
        if len(lines) > BANNER_MAX_LINES:
            lines = lines[:BANNER_MAX_LINES]
            lines[-1] = lines[-1][:BANNER_WIDTH - 40] + " ... (all of it in report.html)"
        out.append((colour, lines))
    return out


def _draw_banners(ax, wrapped: list[tuple[str, list[str]]]) -> None:
    total = sum(len(lines) + 0.8 for _, lines in wrapped)
    top = 1.0
    for colour, lines in wrapped:
        h = (len(lines) + 0.8) / total
        ax.text(0.5, top - 0.5 * h, "\n".join(lines), transform=ax.transAxes, ha="center", va="center",
                fontsize=7.5, color="white", fontweight="bold",
                bbox={"boxstyle": "round,pad=0.4", "facecolor": colour, "edgecolor": "none"})
        top -= h


def draw_report(path: Path, stations, flow, summary: dict, synthetic: bool, layout=None) -> None:
    """Write ``report.png``: banners, PSD along the line, pressure profile, gas and particle
    velocities, the segments named (with ``layout``) and the per-bend table (``result.segments``).

    ``stations`` is the table written to stations.parquet: a pandas DataFrame or its columns,
    {name: (S,) array} (``Forecast.stations_columns``; no pandas needed to draw).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure   # the Agg canvas directly: no pyplot, no backend switch (issue #22)

    wrapped = banner_lines(banners({**summary, "machine_functions": {**summary.get("machine_functions", {}),
                                                                    "synthetic": synthetic}}))
    n_lines = sum(len(lines) + 0.8 for _, lines in wrapped)
    rows = bend_rows(summary)
    fig = Figure(figsize=(8.5, 10.5 + 0.17 * n_lines + (0.3 * len(rows) + 0.6 if rows else 0)), dpi=110,
                 layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ban, axes, tab = _layout_axes(fig, n_lines, len(rows))
    if ban is not None:
        _draw_banners(ban, wrapped)
    _draw_profiles(axes, stations, flow, summary)
    if layout is not None:
        _mark_segments(axes, segment_spans(layout))
    else:
        for e in np.unique(flow.s_m[np.r_[True, np.diff(flow.segment_index) != 0]]):
            for a in axes:
                a.axvline(e, color="0.8", lw=0.6, zorder=0)
    if tab is not None:
        t = tab.table(cellText=rows, colLabels=[textwrap.fill(c, 16) for c in BEND_COLUMNS], loc="center",
                      cellLoc="center")
        t.auto_set_font_size(False)
        t.set_fontsize(7)
        t.scale(1.0, 1.3)
        for j in range(len(BEND_COLUMNS)):
            t[0, j].set_height(1.7 * t[0, j].get_height())
        tab.set_title("breakage per bend (result.segments)", fontsize=9)
        t.set_in_layout(False)   # its grid row is sized for it; measuring its ~150 cells for the layout cost ~0.5 s
    if synthetic:
        fig.text(0.5, 0.5, "ILLUSTRATIVE: synthetic machine functions, not fitted",
                 ha="center", va="center", rotation=30, fontsize=22, color="red", alpha=0.35)
    # one draw (the layout is computed inside it); savefig would draw the figure twice for the constrained layout
    canvas.print_png(path, metadata=_png_metadata(summary))


def _png_metadata(summary: dict) -> dict:
    meta = {"Software": "attrition-toolchain"}
    if summary.get("provenance") is not None:
        meta["provenance"] = json.dumps(summary["provenance"], sort_keys=True)
    return meta


def _draw_profiles(axes, stations, flow, summary: dict) -> None:
    s = np.asarray(stations["s_m"], dtype=float)
    cols = [c for c in stations if c.startswith("mass_frac_")]    # a DataFrame iterates its column names too
    ax = axes[0]
    if cols:
        frac = np.column_stack([np.asarray(stations[c], dtype=float) for c in cols])
        labels = [c.replace("mass_frac_", "").removesuffix("mm") for c in cols]
        ax.stackplot(s, frac.T, labels=labels, alpha=0.85)
        ax.set_ylim(0, 1)
        ax.legend(title="size class (mm)", fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_ylabel("mass fraction")
    br = summary["result"]["breakage_rate"]
    ax.set_title(f"{summary['layout']['name']}\nbreakage rate {100 * br['mean']:.2f} % "
                 f"(95 % CI +/- {100 * br['ci95']:.2f} %), pressure drop "
                 f"{summary['result']['pressure_drop_Pa'] / 1e3:.2f} kPa", fontsize=10, pad=26)
    axes[1].plot(flow.s_m, flow.P_Pa / 1e3, color="k")
    axes[1].set_ylabel("absolute pressure (kPa)")
    axes[2].plot(flow.s_m, flow.u_g_mps, color="k", label="gas (superficial)")
    for i, d in enumerate(flow.d_class_m):
        axes[2].plot(flow.s_m, flow.u_p_mps[i], label=f"particles {d * 1e3:.2f} mm")
    axes[2].set_ylabel("velocity (m/s)")
    axes[2].set_xlabel("distance along the line s (m)")
    axes[2].legend(fontsize=7)
    for a in axes[:2]:
        a.tick_params(labelbottom=False)


def draw_extras(out: Path, layout, stations, summary: dict) -> list[str]:
    """Write ``report_3d.png`` and ``line.vtm`` (plus its folder ``line/``), then ``report.html``
    into the output folder ``out``. A failure of the 3D picture (no OpenGL) is reported on stderr
    and in the page, never fatal. Returns the names written."""
    from .report_html import write_report_html

    written, notes, warnings = draw_3d(out, layout, stations, summary)
    for w in warnings:
        print(w, file=sys.stderr)
    write_report_html(out / "report.html", summary, out, notes=notes)
    return written + ["report.html"]


def draw_3d(out: Path, layout, stations, summary: dict) -> tuple[list[str], list[str], list[str]]:
    """``report_3d.png`` and ``line.vtm`` (plus ``line/``) into ``out`` (nothing without a layout):
    (names written, notes for report.html, warnings for stderr). A failure (no OpenGL) removes what
    it left and becomes a note and a warning: a picture must not lose the forecast."""
    written, notes, warnings = [], [], []
    if layout is not None:
        try:
            from .scene3d import draw_line_3d

            draw_line_3d(out / "report_3d.png", out / "line.vtm", layout, stations, summary)
            written += ["report_3d.png", "line.vtm"]
        except Exception as e:  # noqa: BLE001 - a picture must not lose the forecast
            notes, warnings = no_3d(out, e)
    return written, notes, warnings


def no_3d(out: Path, e: BaseException) -> tuple[list[str], list[str]]:
    """After a failed 3D picture: remove what it left in ``out``; (its note for report.html, its warning)."""
    for p in (out / "report_3d.png", out / "line.vtm"):
        p.unlink(missing_ok=True)
    shutil.rmtree(out / "line", ignore_errors=True)
    return [f"no 3D view: {type(e).__name__}: {e}"], [f"warning: report_3d.png not drawn ({type(e).__name__}: {e})"]


def draw_3d_and_view(out: Path, layout, stations, summary: dict, interactive: bool):
    """:func:`draw_3d`, then the interactive view of report.html from the line.vtm it wrote
    (``report_html.interactive_view``; "" when ``interactive`` is off or line.vtm is missing):
    (names written, notes, warnings, view). The 3D half of the pictures, for one worker process."""
    from .report_html import interactive_view

    written, notes, warnings = draw_3d(out, layout, stations, summary)
    return written, notes, warnings, interactive_view(out, notes, enabled=interactive)


def flow_profiles(flow):
    """The arrays of the 1D flow that report.png draws (s_m, P_Pa, u_g_mps, u_p_mps, d_class_m,
    segment_index) in a plain namespace: picklable and drawable without importing predictor.flow1d
    (and its scipy) in a picture worker."""
    from types import SimpleNamespace

    return SimpleNamespace(**{k: np.asarray(getattr(flow, k)) for k in
                              ("s_m", "P_Pa", "u_g_mps", "u_p_mps", "d_class_m", "segment_index")})
