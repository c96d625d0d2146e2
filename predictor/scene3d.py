"""3D pictures and ParaView files of a forecast (pyvista, off-screen: no display needed).

``report_3d.png`` and ``line.vtm`` of every ``predictor run``: the line as a tube along its 3D
centreline, coloured by the cumulative breakage (mass fraction below the feed's size classes),
bends labelled. :func:`offscreen_pyvista` is also what the CFD-DEM impact pictures use.
:func:`interactive_html` turns ``line.vtm`` into the interactive view of ``report.html``: the same
tube and colours, serialised for vtk.js (trame-vtk's serialisers and its offline viewer page, no
server, no network).
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

FEED_LOSS = "mass_below_feed_sizes"       # point array of the centreline: mass fraction (1)
_CLASS = re.compile(r"^mass_frac_([0-9.eE+-]+)-([0-9.eE+-]+)mm$")


def offscreen_pyvista():
    """pyvista set up to render without a display: without ``DISPLAY`` VTK's EGL window (Mesa's
    software renderer, Debian packages libegl1 libegl-mesa0 libgl1-mesa-dri), not X."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    pv.OFF_SCREEN = True
    return pv


def feed_loss_along(stations, feed_lo_m: float) -> np.ndarray:
    """Mass fraction no longer in the feed's size classes (classes whose upper edge is at or below
    the feed's lower edge ``feed_lo_m``) at each station of ``stations`` (stations.parquet: a pandas
    DataFrame or its columns, {name: (S,) array})."""
    below = np.zeros(len(np.asarray(stations["s_m"])))
    for col in stations:                   # column names, of a DataFrame as of a dict
        m = _CLASS.match(col)
        if m and float(m.group(2)) * 1e-3 <= feed_lo_m * (1 + 1e-9):
            below += np.asarray(stations[col], dtype=float)
    return below


def line_samples(cl, ds_m: float, step_deg: float = 5.0) -> np.ndarray:
    """Arc lengths along the centreline: every ``ds_m``, bends every ``step_deg`` or closer,
    every segment end."""
    pieces = []
    for g in cl.segments:
        n = int(np.ceil(g.length_m / ds_m))
        if g.kind == "bend":
            n = max(n, int(np.ceil(np.degrees(g.deflection_rad) / step_deg)))
        pieces.append(np.linspace(g.s_start_m, g.s_end_m, max(n, 1) + 1))
    return np.unique(np.concatenate(pieces))


def bend_labels(cl) -> list[tuple[np.ndarray, str, dict]]:
    """(position of the bend's middle, label, data) of each bend, numbered from the feed."""
    out = []
    bends = [g for g in cl.segments if g.kind == "bend"]
    for k, g in enumerate(bends, 1):
        deg = float(np.degrees(g.deflection_rad))
        mid = cl.point(np.array([0.5 * (g.s_start_m + g.s_end_m)]))[0]
        out.append((mid, f"bend {k} ({deg:.0f} deg) at s = {g.s_start_m:.1f} m",
                    {"bend_number": k, "segment_index": g.index, "deflection_deg": deg, "s_start_m": g.s_start_m}))
    return out


def line_scene(layout, stations, provenance: dict | None = None):
    """The forecast as a pyvista MultiBlock: ``centreline`` (polyline with s_m, the feed loss and
    the cumulative wall collisions per particle as point data), ``pipe_wall`` (tube of the pipe
    radius) and ``bends`` (a point in each bend's middle with its number, deflection and start)."""
    pv = offscreen_pyvista()
    cl = layout.centreline()
    D = float(layout.pipe.diameter_m)
    s = line_samples(cl, ds_m=max(D, cl.length_m / 1500.0))
    xyz = cl.point(s)
    st_s = np.asarray(stations["s_m"], dtype=float)
    line = pv.lines_from_points(xyz)
    line.point_data["s_m"] = s
    line.point_data[FEED_LOSS] = np.interp(s, st_s, feed_loss_along(stations, layout.solids.psd.edges_m[0]))
    if "collisions_wall_mean" in stations:
        line.point_data["collisions_wall_per_particle"] = np.interp(s, st_s, np.asarray(stations["collisions_wall_mean"], dtype=float))
    line.point_data["segment_index"] = cl.segment_index(s).astype(np.int32)
    wall = line.tube(radius=D / 2.0, n_sides=24, capping=False)
    labels = bend_labels(cl)
    bends = pv.PolyData(np.array([p for p, _, _ in labels]).reshape(-1, 3))
    for key in ("bend_number", "segment_index", "deflection_deg", "s_start_m"):
        bends.point_data[key] = np.array([d[key] for _, _, d in labels], dtype=float)
    line.field_data["pipe_diameter_m"] = [D]
    blocks = pv.MultiBlock({"centreline": line, "pipe_wall": wall, "bends": bends})
    if provenance is not None:
        text = json.dumps(provenance, sort_keys=True)
        for b in (line, wall, bends):
            b.field_data["provenance"] = [text]
    return blocks, [lab for _, lab, _ in labels]


def display_tube(line, D: float, n_sides: int = 20):
    """(tube drawn along the centreline ``line`` with the point array ``loss_pct`` (%), its radius):
    the pipe radius, or 1/150 of the line's extent on long lines so that the tube stays visible."""
    extent = float(np.max(np.ptp(line.points, axis=0))) or D
    r_draw = max(D / 2.0, extent / 150.0)
    tube = line.tube(radius=r_draw, n_sides=n_sides, capping=True)
    tube.point_data["loss_pct"] = 100.0 * np.asarray(tube.point_data[FEED_LOSS])
    return tube, r_draw


INTERACTIVE_SCALARS = "cumulative breakage (%)"   # the colour bar's title in the interactive view
MARKERS = {"bends": "red", "feed": "green", "outlet": "black"}


def interactive_html(vtm: Path, window_size=(1000, 700)) -> str:
    """A self-contained HTML page (vtk.js offline viewer with the scene embedded, about 1 MB) of the
    line in ``line.vtm``: the tube coloured by the cumulative breakage as in ``report_3d.png``, a
    red sphere in each bend's middle, green at the feed, black at the outlet. Rotate, pan and zoom
    with the mouse. Text labels are not carried (vtk.js has no serialiser for VTK's label actors):
    the page around it names the bends. Needs trame-vtk; no display, no server (pyvista's own
    ``Plotter.export_html`` goes through trame-pyvista, which starts a trame/wslink server to
    serialise the same scene)."""
    import base64
    import io
    import zipfile

    from trame_vtk.modules.vtk.serializers import (SynchronizationContext, extract_array_hash,
                                                   initialize_serializers, reference_id, serialize)
    from trame_vtk.tools.vtksz2html import HTML_VIEWER_PATH

    pv = offscreen_pyvista()
    blocks = pv.read(vtm)
    line = blocks["centreline"]
    D = float(line.field_data["pipe_diameter_m"][0]) if "pipe_diameter_m" in line.field_data else 0.0
    tube, r_draw = display_tube(line, D, n_sides=12)     # 12 sides: two thirds of the bytes, looks the same
    tube.point_data[INTERACTIVE_SCALARS] = tube.point_data["loss_pct"]
    for name in list(tube.point_data):
        if name != INTERACTIVE_SCALARS:
            tube.point_data.remove(name)
    tube.field_data.clear()
    loss = np.asarray(tube.point_data[INTERACTIVE_SCALARS])
    p = pv.Plotter(off_screen=True, window_size=window_size)
    try:
        p.set_background("white")
        p.add_mesh(tube, scalars=INTERACTIVE_SCALARS, cmap="viridis", clim=[0.0, max(float(loss.max()), 1e-3)],
                   scalar_bar_args={"title": INTERACTIVE_SCALARS, "color": "black", "fmt": "%.2f"})
        ends = line.points[[0, -1]]
        ball = pv.Sphere(radius=1.6 * r_draw, theta_resolution=16, phi_resolution=12)
        for name, pts in (("bends", blocks["bends"].points.reshape(-1, 3)), ("feed", ends[:1]), ("outlet", ends[1:])):
            for c in pts:
                p.add_mesh(_moved(ball, c), color=MARKERS[name])
        p.view_isometric()
        p.camera.zoom(0.9)
        p.render()
        rw = p.render_window
        initialize_serializers()
        ctx = SynchronizationContext()
        ctx.set_ignore_last_dependencies(True)
        cam = rw.GetRenderers().GetFirstRenderer().GetActiveCamera()
        scene = serialize(None, rw, "1", ctx, 1)
        scene["extra"] = {"vtkRefId": reference_id(rw), "centerOfRotation": cam.GetFocalPoint(),
                          "camera": reference_id(cam)}
        hashes = {e["hash"]: dict(**e, content=ctx.get_cached_data_array(e["hash"], False))
                  for e in extract_array_hash(scene)}
    finally:
        p.close()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("index.json", json.dumps({"hashes": hashes, "scene": scene}), compress_type=zipfile.ZIP_DEFLATED)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    viewer = _offline_viewer(Path(HTML_VIEWER_PATH).read_text(encoding="utf-8"))
    loader = ("<script>function loadDataSet(){var c=document.querySelector('.content')||document.body;"
              f'OfflineLocalView.load(c,{{base64Str:"{data}"}});}}</script>\n')
    return viewer.replace("</body>", loader + "</body>", 1)


def _moved(mesh, centre):
    """A copy of ``mesh`` (made at the origin) moved to ``centre``: the points pv.Sphere(center=...)
    gives (its transform, the identity plus the shift, is done in the points' own precision: the same
    floats), without a transform filter per marker (about 7 ms each, 22 markers on the 1 km line)."""
    out = mesh.copy()
    pts = np.asarray(mesh.points)
    out.points = pts + np.asarray(centre, dtype=float).astype(pts.dtype)
    return out


_FAVICON = re.compile(r"`https://kitware\.github\.io/vtk-js/icon/favicon-\$\{\w+\}x\$\{\w+\}\.png`")


def _offline_viewer(text: str) -> str:
    """trame-vtk's viewer page without its one network use: vtk.js adds favicons from
    kitware.github.io to the page's head (cosmetic; offline the browser just fails to load them)."""
    text, n = _FAVICON.subn("`data:,`", text)
    if n != 1:
        raise RuntimeError("trame-vtk's offline viewer changed (favicon link not found): check it for network use")
    return text.replace("<title>VTK.js | Example - OfflineLocalView</title>", "<title>line in 3D</title>")


def save_png(path: Path, img: np.ndarray, provenance: dict | None) -> None:
    """PNG of an RGB(A) image with the provenance block as a PNG text chunk ``provenance``."""
    import matplotlib.image

    meta = {"Software": "attrition-toolchain"}
    if provenance is not None:
        meta["provenance"] = json.dumps(provenance, sort_keys=True)
    matplotlib.image.imsave(path, img, format="png", metadata=meta)


def draw_line_3d(png: Path, vtm: Path, layout, stations, summary: dict) -> None:
    """Write ``report_3d.png`` and ``line.vtm`` (with its block folder ``line/``) of a forecast."""
    pv = offscreen_pyvista()
    prov = summary.get("provenance")
    blocks, labels = line_scene(layout, stations, prov)
    blocks.save(vtm)
    line = blocks["centreline"]
    D = float(layout.pipe.diameter_m)
    tube, r_draw = display_tube(line, D)
    loss = np.asarray(tube.point_data["loss_pct"])
    p = pv.Plotter(off_screen=True, window_size=(1200, 900))
    p.set_background("white")
    p.add_mesh(tube, scalars="loss_pct", cmap="viridis", clim=[0.0, max(float(loss.max()), 1e-3)],
               scalar_bar_args={"title": "cumulative breakage: mass below the feed sizes (%)", "color": "black",
                                "vertical": False, "position_x": 0.25, "position_y": 0.03, "width": 0.5,
                                "height": 0.08, "fmt": "%.2f"})
    ends = line.points[[0, -1]]
    pts = np.vstack([blocks["bends"].points.reshape(-1, 3), ends])
    texts = labels + ["feed (s = 0 m)", f"outlet (s = {float(line.point_data['s_m'][-1]):.1f} m)"]
    p.add_point_labels(pts, texts, font_size=16, text_color="black", shape_color="white", shape_opacity=0.8,
                       point_color="red", point_size=8, always_visible=True)
    br = summary["result"]["breakage_rate"]
    title = f"{summary['layout']['name']}: breakage rate {100 * br['mean']:.2f} %"
    if r_draw > D / 2.0:
        title += f"\n(tube drawn {2 * r_draw / D:.0f}x the pipe diameter)"
    p.add_text(title, position="upper_left", font_size=11, color="black")
    p.show_axes()
    p.view_isometric()
    p.camera.zoom(0.9)
    img = p.screenshot(return_img=True)
    p.close()
    save_png(png, img, prov)
