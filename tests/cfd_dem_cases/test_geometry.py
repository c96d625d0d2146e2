"""O-grid generator and STL walls: exact geometry on the centreline (no OpenFOAM needed),
plus one real-mesh check that the STL walls and the CFD wall points coincide."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cfd_dem_cases.case import load_case
from cfd_dem_cases.geometry import build_ogrid, exact_frames, read_stl, wall_triangles, write_wall_stls
from ofcase_helpers import bend, straight


def _grid(foam_case, segments, mesh=""):
    case = load_case(foam_case(segments, mesh=mesh))
    return case, build_ogrid(case.centreline, case.diameter_m, case.mesh)


def test_frames_are_orthonormal_and_continuous(foam_case):
    case, _ = _grid(foam_case, straight(0.2) + bend(90, 1.5, "up") + straight(0.2) + bend(60, 2.0, "down") + straight(0.3))
    cl = case.centreline
    s = np.linspace(0, cl.length_m, 777)
    c, t, n1, n2 = exact_frames(cl, s)
    for a, b in ((t, n1), (t, n2), (n1, n2)):
        assert np.max(np.abs(np.sum(a * b, axis=1))) < 1e-12
    for v in (t, n1, n2):
        assert np.allclose(np.linalg.norm(v, axis=1), 1.0)
    assert np.allclose(np.cross(n1, n2), t, atol=1e-12)  # right-handed (t, n1, n2)
    assert np.max(np.linalg.norm(np.diff(n1, axis=0), axis=1)) < 0.05  # no jumps
    assert np.allclose(t, cl.tangent(s), atol=1e-9)
    # the layout's own (discretely transported) frame agrees closely
    _, m1, _ = cl.frame(s)
    assert np.max(np.linalg.norm(m1 - n1, axis=1)) < 0.02


@pytest.mark.parametrize("deflection", [5, 30, 90, 150, 180])
@pytest.mark.parametrize("r_over_d", [1.0, 1.5, 3.0])
def test_vertices_and_arc_points_lie_on_the_pipe(foam_case, deflection, r_over_d):
    case, grid = _grid(foam_case, straight(0.1) + bend(deflection, r_over_d) + straight(0.1),
                       mesh="cells_across = 4\ncells_radial = 2\naxial_cell_m = 0.02")
    R = case.diameter_m / 2
    cl = case.centreline
    v = grid.vertices.reshape(-1, 8, 3)
    _, _, r_out = cl.project(v[:, 4:].reshape(-1, 3))
    _, _, r_core = cl.project(v[:, :4].reshape(-1, 3))
    assert np.allclose(r_out, R, rtol=0, atol=1e-12)
    assert np.allclose(r_core, case.mesh.core_fraction * R, rtol=0, atol=1e-12)
    mids = np.array([m for a, b, m in grid.edges])
    _, _, r_mid = cl.project(mids)
    ok_r = np.isclose(r_mid, R, atol=1e-12) | np.isclose(r_mid, case.mesh.core_fraction * R, atol=1e-12)
    assert ok_r.all()
    # blocks are right-handed and the bend is cut into layers of at most bend_cell_deg
    for ids, *_ in grid.blocks():
        p = grid.vertices[ids]
        assert np.dot(np.cross(p[1] - p[0], p[3] - p[0]), p[4] - p[0]) > 0
    n_bend_layers = sum(r.n_axial for r in grid.rings if r.segment == 1)
    assert n_bend_layers >= math.ceil(deflection / case.mesh.bend_cell_deg - 1e-9)
    # patches: every outer face is on exactly one wall patch; inlet/outlet have 5 faces
    assert len(grid.patches["inlet"][1]) == 5 and len(grid.patches["outlet"][1]) == 5
    n_wall = sum(len(f) for name, (k, f) in grid.patches.items() if name.startswith("wall_"))
    assert n_wall == 4 * len(grid.rings)


def test_slices_cover_the_line_once(foam_case):
    case, grid = _grid(foam_case, straight(0.45) + bend(90, 1.5) + straight(0.3), mesh="slice_length_m = 0.1")
    r = grid.slice_s_m
    assert r[0, 0] == pytest.approx(0.0) and r[-1, 1] == pytest.approx(case.centreline.length_m)
    assert np.allclose(r[1:, 0], r[:-1, 1])
    assert grid.n_slices == len(r) == len({ring.slice for ring in grid.rings})
    assert np.all(np.diff(r, axis=1) > 0.05) and np.all(np.diff(r, axis=1) < 0.2)


def test_stl_walls_are_on_the_pipe_with_inward_normals(foam_case, tmp_path):
    case, grid = _grid(foam_case, straight(0.2) + bend(120, 1.0, "up") + straight(0.2))
    cl = case.centreline
    R = case.diameter_m / 2
    paths = write_wall_stls(cl, grid, case.diameter_m, tmp_path / "stl", refine=2)
    assert [p.name for p in paths] == ["wall_0.stl", "wall_1.stl", "wall_2.stl"]
    total_area = 0.0
    for k, p in enumerate(paths):
        tri = read_stl(p)
        s, seg, r = cl.project(tri.reshape(-1, 3))
        assert np.allclose(r, R, atol=1e-9)
        g = cl.segments[k]
        assert s.min() == pytest.approx(g.s_start_m, abs=1e-9) and s.max() == pytest.approx(g.s_end_m, abs=1e-9)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        centre = tri.mean(axis=1)
        s_c, _, _ = cl.project(centre)
        inward = cl.point(s_c) - centre
        assert np.all(np.sum(n * inward, axis=1) > 0)
        total_area += 0.5 * np.linalg.norm(n, axis=1).sum()
    # faceted cylinder/torus: lateral area 2 pi R L (Pappus for the torus) to the facet factor
    n_phi = 4 * grid.cells_across * 2
    facet = math.sin(math.pi / n_phi) / (math.pi / n_phi)
    assert total_area == pytest.approx(2 * math.pi * R * cl.length_m * facet, rel=2e-3)


def test_stl_contains_every_cfd_wall_vertex(foam_case):
    case, grid = _grid(foam_case, straight(0.1) + bend(90, 1.5) + straight(0.1))
    from scipy.spatial import cKDTree

    for g in case.centreline.segments:
        tri = wall_triangles(case.centreline, grid, case.diameter_m, g.index, refine=3)
        tree = cKDTree(tri.reshape(-1, 3))
        ids = {i for f in grid.patches[f"wall_{g.index}"][1] for i in f}
        d, _ = tree.query(grid.vertices[sorted(ids)])
        assert d.max() < 1e-12


@pytest.mark.slow
def test_cfd_wall_points_coincide_with_stl(foam_case, tmp_path):
    """Real blockMesh: every CFD wall point (including blockMesh's interpolated arc points)
    is an STL vertex to a tiny fraction of a cell, and lies on the analytic pipe wall."""
    from scipy.spatial import cKDTree

    from cfd_dem_cases.mesh import boundary_points, build_mesh

    case = load_case(foam_case(straight(0.15) + bend(90, 1.5, "up") + straight(0.1, None),
                               mesh="cells_across = 4\ncells_radial = 2\naxial_cell_m = 0.025"))
    res = build_mesh(case, tmp_path / "of", enforce_rules=False)
    pts = boundary_points(res.case_dir, "wall")
    R = case.diameter_m / 2
    _, _, r = case.centreline.project(pts)
    cell = (case.diameter_m * math.pi / (4 * case.mesh.cells_across))
    assert np.max(np.abs(r - R)) < 1e-3 * cell
    stl = np.concatenate([read_stl(p).reshape(-1, 3) for p in res.wall_stls])
    d, _ = cKDTree(stl).query(pts)
    assert d.max() < 1e-3 * cell
