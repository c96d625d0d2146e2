"""report.html of a line with a riser: the segments named as in report.png (bends with their
deflection, direction and position, risers with their length), and the interactive 3D view
(vtk.js in an <iframe srcdoc>) rendering offline in headless Chromium without errors."""
from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from predictor import report_html, scene3d
from predictor.cli import main
from predictor.layout import layout_to_dict, load_layout

REPO = Path(__file__).resolve().parents[2]

# the demo elbow's gas, solids and functions; the line: 3 m horizontal, up into a 4 m riser, over into 2 m horizontal
RISER_LINE = f"""format_version = 1
name = "riser test line"
material = "{REPO / 'data/materials/gangue.toml'}"
machine_functions = "{REPO / 'data/machine_functions/gangue_elbow.json'}"
[pipe]
diameter_m = 0.05
roughness_m = 1.0e-6
[gas]
superficial_velocity_mps = 25.0
pressure_Pa = 209541.8
pressure_at = "inlet"
temperature_K = 293.15
[solids]
mass_flow_kgps = 1.0
feed_velocity_ratio = 0.4
[solids.psd]
edges_m = [0.007, 0.009]
mass_fractions = [1.0]
[[segments]]
kind = "straight"
length_m = 3.0
inclination_deg = 0.0
[[segments]]
kind = "bend"
deflection_deg = 90.0
radius_over_D = 2.0
plane = "up"
[[segments]]
kind = "straight"
length_m = 4.0
inclination_deg = 90.0
[[segments]]
kind = "bend"
deflection_deg = 90.0
radius_over_D = 2.0
plane = "down"
[[segments]]
kind = "straight"
length_m = 2.0
inclination_deg = 0.0
"""


@pytest.fixture(scope="module")
def riser_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("riser") / "riser.toml"
    path.write_text(RISER_LINE)
    return path


@pytest.fixture(scope="module")
def riser_run(tmp_path_factory, riser_toml):
    out = tmp_path_factory.mktemp("riser_out") / "out"      # never inside an input's folder
    assert main(["run", str(riser_toml), "--out", str(out), "--particles", "200", "--seeds", "2", "--quiet"]) == 0
    return out


def _first_column(page: str) -> list[str]:
    table = page.split('id="segments"')[1].split("</table>")[0]
    return [html.unescape(c) for c in re.findall(r"<tr><td class=l>(.*?)</td>", table)]


def test_the_table_names_bends_and_risers_as_report_png_does(riser_run, riser_toml):
    names = _first_column((riser_run / "report.html").read_text())
    assert names == ["horizontal 1 (3.0 m)", "bend 1 (90 deg, horizontal to up) at s = 3.0 m", "riser 1 (vertical, 4.0 m)",
                     f"bend 2 (90 deg, up to horizontal) at s = {3.0 + 0.05 * np.pi / 2 * 2 + 4.0:.1f} m",
                     "horizontal 2 (2.0 m)"]
    # the labels of report.png (report.segment_spans) and of report_3d.png (scene3d.bend_labels) lead each name
    layout = load_layout(riser_toml)
    from predictor.report import segment_spans

    for sp, name in zip(segment_spans(layout), names):
        assert name.startswith(sp["label"].split(" (")[0])
    for (_, label, _), name in zip(scene3d.bend_labels(layout.centreline()), [n for n in names if n.startswith("bend")]):
        assert name.split(" (")[0] == label.split(" (")[0] and name.endswith(label.split(") ")[1])


def test_long_line_names_every_riser_and_horizontal_turn():
    names = report_html.segment_names(json.loads(json.dumps(layout_to_dict(load_layout(REPO / "examples/long_line_1km.toml")))))
    values = list(names.values())
    risers = [v for v in values if v.startswith("riser ")]
    assert risers and all(re.fullmatch(r"riser \d+ \(vertical, [\d.]+ m\)", v) for v in risers)
    assert [int(v.split()[1]) for v in risers] == list(range(1, len(risers) + 1))
    bends = [v for v in values if v.startswith("bend ")]
    assert len(bends) == 20 and any("left" in b for b in bends) and any("horizontal to up" in b for b in bends)


def test_without_the_full_layout_the_table_falls_back_to_indices():
    seg = {"index": 0, "kind": "straight", "bend_number": None, "s_start_m": 0.0, "s_end_m": 1.0, "breakage_rate": {}}
    rows = report_html.segment_rows({"layout": {"name": "x"}, "result": {"segments": [seg]}})
    assert rows[0][0] == "segment 0"


def _viewer(page: str) -> str:
    m = re.search(r'<iframe id="line-3d-view"[^>]*srcdoc="([^"]*)"', page)
    assert m, "no interactive view in report.html"
    return html.unescape(m.group(1))


def test_the_interactive_view_is_embedded_and_needs_no_network(riser_run):
    page = (riser_run / "report.html").read_text()
    doc = _viewer(page)
    assert "OfflineLocalView.load" in doc and "base64Str" in doc
    assert not re.search(r"""(src|href)\s*=\s*["'`]?\s*(https?:|//)""", doc)
    assert not re.search(r"""`https?://""", doc)             # no URL built at run time (vtk.js' favicons are patched out)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//|file:)""", page)
    assert "no interactive 3D view" not in page
    assert len(doc) < 3_000_000


def test_no_interactive_3d_leaves_the_view_out(tmp_path, riser_run, riser_toml, capsys):
    out = tmp_path / "plain"
    try:
        assert main(["run", str(riser_toml), "--out", str(out), "--particles", "50", "--seeds", "1",
                     "--quiet", "--no-interactive-3d"]) == 0
    finally:
        report_html.INTERACTIVE_3D = True
    page = (out / "report.html").read_text()
    assert "line-3d-view" not in page and 'id="line-3d"' in page and (out / "line.vtm").is_file()
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "--no-interactive-3d" in capsys.readouterr().out


def test_a_failing_interactive_view_keeps_the_page(riser_run, tmp_path, monkeypatch):
    def broken(*a, **k):
        raise ImportError("no trame-vtk here")

    monkeypatch.setattr(scene3d, "interactive_html", broken)
    summary = json.loads((riser_run / "summary.json").read_text())
    page = report_html.report_html(summary, riser_run)
    assert "line-3d-view" not in page and "no interactive 3D view: ImportError: no trame-vtk here" in page


# Offline: a content security policy that lets nothing be fetched (only inline scripts and styles,
# data: and blob: URLs); every error, console error and policy violation is collected.
PROBE = """<meta http-equiv="Content-Security-Policy" content="default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; \
style-src 'unsafe-inline'; img-src data: blob:; font-src data:; worker-src blob:; connect-src data: blob:">
<script>var errs=[];window.addEventListener("error",function(e){errs.push("error:"+String(e.message||(e.target&&e.target.tagName)))},true);
window.addEventListener("unhandledrejection",function(e){errs.push("rejection:"+String(e.reason))});
document.addEventListener("securitypolicyviolation",function(e){errs.push("csp:"+e.blockedURI+" "+e.violatedDirective)});
var ce=console.error;console.error=function(){errs.push("console:"+Array.prototype.join.call(arguments," "));ce.apply(console,arguments)};
window.addEventListener("load",function(){setTimeout(function(){var c=document.querySelectorAll("canvas"),o=[];
c.forEach(function(x){o.push(x.width+"x"+x.height)});var d=document.createElement("div");d.id="render-check";
d.textContent="canvases:"+o.join(",")+"|errors:"+errs.join(";");document.body.appendChild(d)},3000)});</script>"""

CHROMIUM = ["--headless", "--no-sandbox", "--no-first-run", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader", "--window-size=1000,700", "--virtual-time-budget=15000"]


def test_the_interactive_view_renders_offline_in_headless_chromium(riser_run, tmp_path):
    """The viewer alone, under a no-network policy: no error, a WebGL canvas, and the screenshot
    shows the tube in the colour map (WebGL through SwiftShader: no GPU, no display)."""
    from PIL import Image

    exe = shutil.which("chromium")
    assert exe, "chromium is installed by `make setup` (tools/setup_system.sh)"
    doc = _viewer((riser_run / "report.html").read_text())
    probe = tmp_path / "viewer.html"
    probe.write_text(doc.replace("<head>", "<head>" + PROBE, 1))
    res = subprocess.run([exe, *CHROMIUM, "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'<div id="render-check">([^<]*)</div>', res.stdout)
    assert m, res.stdout[-2000:]
    canvases, errors = html.unescape(m.group(1)).split("|errors:")
    assert errors == ""
    sizes = [tuple(map(int, c.split("x"))) for c in canvases.removeprefix("canvases:").split(",") if c]
    assert any(w >= 500 and h >= 300 for w, h in sizes), canvases
    shot = tmp_path / "viewer.png"
    res = subprocess.run([exe, *CHROMIUM, f"--screenshot={shot}", probe.as_uri()], capture_output=True, text=True,
                         timeout=180, cwd=tmp_path)
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    rgb = np.asarray(Image.open(shot).convert("RGB"), dtype=float) / 255.0
    coloured = np.ptp(rgb, axis=-1) > 0.2          # the tube and the colour bar, not the white background
    assert coloured.mean() > 0.002


def test_the_page_with_the_view_loads_without_errors_in_headless_chromium(riser_run, tmp_path):
    """The whole page: no load error in it, the view's frame holds the vtk.js canvas."""
    exe = shutil.which("chromium")
    assert exe
    page = (riser_run / "report.html").read_text()
    probe = page.replace("<head>", "<head>" + PROBE.replace('document.querySelectorAll("canvas")',
                                                           'document.getElementById("line-3d-view").contentDocument'
                                                           '.querySelectorAll("canvas")'), 1)
    (tmp_path / "page.html").write_text(probe)
    res = subprocess.run([exe, *CHROMIUM, "--dump-dom", (tmp_path / "page.html").as_uri()], capture_output=True,
                         text=True, timeout=180)
    assert res.returncode == 0, res.stderr[-2000:]
    m = re.search(r'<div id="render-check">([^<]*)</div>', res.stdout)
    assert m, res.stdout[-2000:]
    canvases, errors = html.unescape(m.group(1)).split("|errors:")
    assert errors == "" and canvases != "canvases:", m.group(1)


def test_the_markers_are_the_spheres_pyvista_would_make_there():
    """scene3d._moved (one sphere, moved) gives the points, faces and normals of pv.Sphere(center=...)."""
    pv = scene3d.offscreen_pyvista()
    ball = pv.Sphere(radius=0.6, theta_resolution=16, phi_resolution=12)
    for c in np.random.default_rng(1).uniform(-300.0, 300.0, (20, 3)):
        a, b = pv.Sphere(radius=0.6, center=c, theta_resolution=16, phi_resolution=12), scene3d._moved(ball, c)
        assert a.points.dtype == b.points.dtype and np.array_equal(a.points, b.points)
        assert np.array_equal(a.faces, b.faces) and np.array_equal(a.point_data["Normals"], b.point_data["Normals"])
