"""``report.html``: one self-contained page per forecast (no network).

The banners of :func:`predictor.report.banners`, the headline numbers, the pictures of the run
embedded as base64 PNG (``report.png``, ``report_3d.png``), the interactive 3D view of the line
(``line.vtm`` through :func:`predictor.scene3d.interactive_html`, in an ``<iframe srcdoc>``: the
page's only scripts, about 1.1 MB; off with ``predictor run --no-interactive-3d``), the
per-segment table when the summary has ``result.segments`` with the bends and risers named as in
``report.png``, the notes and warnings of ``summary.json`` (out-of-range conditions,
extrapolations, regime checks) and the provenance block.
"""
from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

from .report import BEND_COLUMNS, _num, _pct, banners, segment_spans

INTERACTIVE_3D = True     # predictor run --no-interactive-3d sets it False: no vtk.js view in the page

CSS = """body{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}
.banner{color:#fff;font-weight:bold;padding:.6em 1em;margin:.4em 0;border-radius:6px}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:.25em .6em;text-align:right}
th{background:#eee}td{white-space:nowrap}td.l,th.l{text-align:left}td.w{white-space:normal;text-align:left}img{max-width:100%;border:1px solid #ddd}
.fail{color:#b00020;font-weight:bold}pre{background:#f6f6f6;padding:.5em;overflow-x:auto;font-size:80%}"""

SEGMENT_COLUMNS = ["segment", "kind", "s (m)"] + BEND_COLUMNS[1:2] + BEND_COLUMNS[3:]


def _e(x) -> str:
    return html.escape(str(x))


def _img(path: Path, element_id: str, alt: str) -> str:
    if not path.is_file():
        return ""
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img id="{element_id}" alt="{_e(alt)}" src="data:image/png;base64,{data}"><figcaption>{_e(alt)}</figcaption></figure>'


def _table(header: list[str], rows: list[list], element_id: str) -> str:
    head = "".join(f'<th{" class=l" if k == 0 else ""}>{_e(h)}</th>' for k, h in enumerate(header))
    body = "".join("<tr>" + "".join(f'<td{_cls(k, c)}>{_e(c)}</td>' for k, c in enumerate(r)) + "</tr>" for r in rows)
    return f'<table id="{element_id}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _cls(column: int, value) -> str:
    """First column left-aligned; long text (messages) wraps, numbers stay on one line."""
    return " class=l" if column == 0 else " class=w" if len(str(value)) > 30 else ""


def _leg(t) -> str:
    tz = float(t[2])
    return "up" if tz > 0.97 else "down" if tz < -0.97 else "rising" if tz > 0.09 else "falling" if tz < -0.09 else "horizontal"


def _without_none(x):
    """The summary's layout (``layout_to_dict``) as a layout table again: unset fields (null) left
    out, and a vertical bend's ``turn`` (written for every bend) too."""
    if isinstance(x, dict):
        d = {k: _without_none(v) for k, v in x.items() if v is not None}
        if d.get("kind") == "bend" and d.get("plane", "horizontal") != "horizontal":
            d.pop("turn", None)
        return d
    return [_without_none(v) for v in x] if isinstance(x, list) else x


def segment_names(layout_dict: dict) -> dict[int, str]:
    """{segment index: name} with the labels of ``report.png`` (:func:`predictor.report.segment_spans`),
    numbered per label and made specific: ``bend 2 (90 deg, horizontal to up) at s = 12.3 m``,
    ``bend 1 (90 deg, left) at s = 20.0 m``, ``riser 1 (vertical, 8.0 m)``, ``downcomer 1 (vertical,
    5.0 m)``, ``inclined 1 (30 deg up, 4.0 m)``, ``horizontal 2 (20.0 m)``. Empty if the summary's
    layout does not parse (a summary without the full layout)."""
    from .layout import parse_layout

    try:
        layout = parse_layout(_without_none(layout_dict))   # summary.json writes unset fields as null
        geo = {g.index: g for g in layout.centreline().segments}
        spans = segment_spans(layout)
    except Exception:  # noqa: BLE001 - names are a nicety; the table falls back to indices
        return {}
    names, count = {}, {}
    for sp in spans:
        g, lab = geo[sp["index"]], sp["label"]
        length = sp["s_end_m"] - sp["s_start_m"]
        if sp["kind"] == "bend":
            a, b = _leg(g.t_start), _leg(g.t_end)
            turn = (f"{a} to {b}" if a != b else
                    ("left" if float(np.cross(g.t_start, g.t_end)[2]) > 0 else "right") if a == "horizontal" else a)
            names[sp["index"]] = f"{lab[:-1]}, {turn}) at s = {sp['s_start_m']:.1f} m"
            continue
        kind = lab.split(" ")[0]
        count[kind] = count.get(kind, 0) + 1
        what = {"riser": "vertical, ", "downcomer": "vertical, ", "horizontal": ""}.get(kind)
        if what is None:
            tz = float(g.t_start[2])
            what = f"{abs(np.degrees(np.arcsin(np.clip(tz, -1, 1)))):.0f} deg {'up' if tz > 0 else 'down'}, "
        names[sp["index"]] = f"{kind} {count[kind]} ({what}{length:.1f} m)"
    return names


def segment_rows(summary: dict) -> list[list[str]]:
    """All segments of ``result.segments`` (empty if absent), as table rows, named by
    :func:`segment_names` (``bend k`` and ``segment i`` without the layout)."""
    rows = []
    names = segment_names(summary.get("layout") or {}) if (summary.get("result") or {}).get("segments") else {}
    for seg in (summary.get("result") or {}).get("segments") or []:
        br = seg.get("breakage_rate") or {}
        name = names.get(seg.get("index")) or (
            f"bend {seg.get('bend_number')}" if seg.get("kind") == "bend" else f"segment {seg.get('index')}")
        defl = seg.get("deflection_deg")
        rows.append([name, seg.get("kind", ""), f"{seg.get('s_start_m', float('nan')):.2f}-{seg.get('s_end_m', float('nan')):.2f}",
                     "-" if defl is None else f"{defl:.0f}", _pct(br.get("mean"), br.get("ci95")),
                     _num(seg.get("wall_impacts_per_particle")), _num(seg.get("particle_impacts_per_particle")),
                     _num(seg.get("mean_wall_impact_velocity_mps"))])
    return rows


def _headline(summary: dict) -> str:
    r = summary["result"]
    rows = [["breakage rate (%)", _pct(r["breakage_rate"]["mean"], r["breakage_rate"].get("ci95"))],
            ["sieve loss (%)", _pct(r["sieve_loss"]["mean"], r["sieve_loss"].get("ci95"))],
            ["pressure drop (kPa)", f"{r['pressure_drop_Pa'] / 1e3:.3f}"],
            ["solids loading ratio (1)", _num(r.get("solids_loading_ratio"))]]
    rows += [[f"{k} collisions per particle (1)", _num(v)] for k, v in (r.get("collisions_per_particle") or {}).items()]
    st = summary.get("settings") or {}
    rows.append(["particles x seeds", f"{st.get('n_particles')} x {len(st.get('seeds') or [])}"])
    return _table(["quantity", "value"], rows, "headline")


def _notes(summary: dict, extra: list[str]) -> str:
    mf = summary.get("machine_functions") or {}
    parts = []
    oor = mf.get("out_of_range") or []
    parts.append("<h2>Out-of-range conditions</h2>" + (
        "<ul id=out-of-range>" + "".join(f"<li class=fail>{_e(m)}</li>" for m in oor) + "</ul>" if oor
        else "<p id=out-of-range>none: the line lies inside the fitted range of the machine functions "
             f"({_e(mf.get('file', ''))}).</p>"))
    notes = list(mf.get("extrapolated") or [])
    pm = (summary.get("pickup_margin") or {}).get("message")
    notes += ([pm] if pm else []) + list(extra)
    parts.append("<h2>Notes and extrapolations</h2>" + (
        "<ul id=notes>" + "".join(f"<li>{_e(n)}</li>" for n in notes) + "</ul>" if notes else "<p id=notes>none</p>"))
    reg = [[c.get("name"), "ok" if c.get("ok") else "FAILED", c.get("message")] for c in summary.get("regime") or []]
    if reg:
        parts.append("<h2>Regime checks</h2>" + _table(["check", "result", "message"], reg, "regime"))
    return "".join(parts)


def interactive_view(folder: Path, notes: list[str], enabled: bool | None = None) -> str:
    """The interactive view of ``folder/line.vtm`` in an ``<iframe srcdoc>`` (empty without
    line.vtm or when not ``enabled``, default ``INTERACTIVE_3D``; a failure becomes a note of the page)."""
    vtm = folder / "line.vtm"
    if not (INTERACTIVE_3D if enabled is None else enabled) or not vtm.is_file():
        return ""
    try:
        from .scene3d import interactive_html

        doc = interactive_html(vtm)
    except Exception as e:  # noqa: BLE001 - the static picture stays; the page says why
        notes.append(f"no interactive 3D view: {type(e).__name__}: {e}")
        return ""
    return ('<figure id="line-3d-interactive"><iframe id="line-3d-view" title="the line in 3D, interactive" '
            f'style="width:100%;height:620px;border:1px solid #ddd" srcdoc="{html.escape(doc, quote=True)}"></iframe>'
            "<figcaption>the line in 3D, interactive (drag to rotate, right-drag or shift-drag to pan, wheel to "
            "zoom): coloured by the cumulative breakage (%), red spheres in the bends' middles, green at the feed, "
            "black at the outlet; the bends are named in the table above</figcaption></figure>")


def report_html(summary: dict, folder: Path, notes: list[str] | None = None, view: str | None = None) -> str:
    """The page's text; pictures and the 3D scene (``line.vtm``) are read from ``folder``. ``view``:
    the interactive view made already (:func:`interactive_view`, by a picture worker), else made here."""
    notes = list(notes or [])
    name = summary["layout"]["name"]
    ban = "".join(f'<div class=banner style="background:{c}">{_e(t)}</div>' for c, t in banners(summary))
    seg = segment_rows(summary)
    seg_html = ("<h2>Breakage per segment</h2>" + _table(SEGMENT_COLUMNS, seg, "segments")) if seg else ""
    figs = _img(folder / "report.png", "breakage-figure", "breakage figure: size classes, pressure and velocities along the line")
    figs += _img(folder / "report_3d.png", "line-3d", "the line in 3D, coloured by the cumulative breakage (mass below the feed sizes)")
    figs += interactive_view(folder, notes) if view is None else view
    prov = json.dumps(summary.get("provenance"), indent=1, sort_keys=True)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>Forecast: {_e(name)}</title>'
            f"<style>{CSS}</style></head><body>{ban}<h1>{_e(name)}</h1>"
            f"<p>Material {_e(summary.get('material') if not isinstance(summary.get('material'), dict) else summary['material'].get('name'))}, "
            f"machine functions {_e((summary.get('machine_functions') or {}).get('file', ''))}.</p>"
            f"{_headline(summary)}{seg_html}{figs}{_notes(summary, notes)}"
            f'<h2>Provenance</h2><pre id="provenance">{_e(prov)}</pre></body></html>\n')


def write_report_html(path: Path, summary: dict, folder: Path, notes: list[str] | None = None,
                      view: str | None = None) -> None:
    """Write ``report.html`` (atomically) from the summary and the pictures in ``folder`` (``view``:
    as :func:`report_html`)."""
    from .provenance import write_text_atomic

    write_text_atomic(path, report_html(summary, folder, notes, view))
