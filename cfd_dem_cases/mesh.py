"""Mesh stage: write and run blockMesh, check the mesh, apply the unresolved-coupling cell rules.

``build_mesh(case, case_dir)`` writes the O-grid of :mod:`cfd_dem_cases.geometry` into an
OpenFOAM case, runs ``blockMesh`` and ``checkMesh``, gets cell centres and volumes from
OpenFOAM itself (``postProcess -func writeCellCentres/writeCellVolumes``), writes one STL wall
per segment and checks the rules of unresolved CFD-DEM:

- every CFD cell holds at least ``min_cell_to_particle_volume`` (CFDEM: ~3) volumes of the
  largest particle;
- the first cell centre lies in the wall-function range of y+ (30-300 by default), estimated
  from the friction velocity of the fully developed pipe flow, u_tau = U sqrt(f_D / 8).

A violation raises :class:`InputError` naming the mesh numerics to change.
"""
from __future__ import annotations

import math
import os
import re
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from predictor.validation import InputError

from .case import Case
from .geometry import OGrid, build_ogrid, exact_frames, write_block_mesh_dict, write_wall_stls

FOAM_DIR = "/usr/share/openfoam"


class FoamError(RuntimeError):
    """An OpenFOAM utility failed; the message names the log file."""


def foam_env() -> dict:
    env = dict(os.environ)
    env.setdefault("WM_PROJECT_DIR", FOAM_DIR)
    env.setdefault("OMPI_MCA_btl_vader_single_copy_mechanism", "none")
    env.setdefault("OMPI_MCA_mpi_yield_when_idle", "1")  # shared cores: do not busy-poll
    return env


def run_foam(args: list[str], case_dir: str | Path, log_name: str, n_procs: int = 1,
             check: bool = True) -> str:
    """Run an OpenFOAM binary in ``case_dir`` (in parallel with mpirun for n_procs > 1),
    write its output to ``case_dir/log.<log_name>`` and return it."""
    case_dir = Path(case_dir)
    cmd = list(args)
    if n_procs > 1:
        cmd = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(n_procs)] + cmd + ["-parallel"]
    res = subprocess.run(cmd, cwd=case_dir, env=foam_env(), capture_output=True, text=True)
    log = res.stdout + res.stderr
    (case_dir / f"log.{log_name}").write_text(log)
    if check and res.returncode != 0:
        tail = "\n".join(log.strip().splitlines()[-15:])
        raise FoamError(f"{args[0]} failed (exit {res.returncode}), see {case_dir / ('log.' + log_name)}:\n{tail}")
    return log


# --------------------------------------------------------------------------- minimal system files
def write_base_system(case_dir: Path, write_format: str = "binary") -> None:
    """controlDict / fvSchemes / fvSolution just sufficient for the mesh utilities
    (the gas stage overwrites them with the full solver settings)."""
    from foamlib import FoamFile

    sysdir = case_dir / "system"
    sysdir.mkdir(parents=True, exist_ok=True)
    (case_dir / "constant").mkdir(exist_ok=True)
    cd = FoamFile(sysdir / "controlDict")
    with cd:
        cd["application"] = "simpleFoam"
        cd["startFrom"] = "latestTime"
        cd["startTime"] = 0
        cd["stopAt"] = "endTime"
        cd["endTime"] = 1
        cd["deltaT"] = 1
        cd["writeControl"] = "timeStep"
        cd["writeInterval"] = 1
        cd["writeFormat"] = write_format
        cd["writePrecision"] = 12
        cd["writeCompression"] = False
        cd["timeFormat"] = "general"
        cd["runTimeModifiable"] = True
    fs = FoamFile(sysdir / "fvSchemes")
    if not fs.path.exists():
        with fs:
            fs["ddtSchemes"] = {"default": "steadyState"}
            fs["gradSchemes"] = {"default": ("Gauss", "linear")}
            fs["divSchemes"] = {"default": "none"}
            fs["laplacianSchemes"] = {"default": ("Gauss", "linear", "corrected")}
            fs["interpolationSchemes"] = {"default": "linear"}
            fs["snGradSchemes"] = {"default": "corrected"}
            fs["wallDist"] = {"method": "meshWave"}
    fv = FoamFile(sysdir / "fvSolution")
    if not fv.path.exists():
        with fv:
            fv["solvers"] = {}


# --------------------------------------------------------------------------- checkMesh
def parse_checkmesh(log: str) -> dict:
    """Summary numbers of a checkMesh log."""
    def num(pattern: str, cast=float):
        m = re.search(pattern, log)
        return cast(m.group(1)) if m else None

    failed = num(r"Failed (\d+) mesh checks", int)
    return {
        "points": num(r"\n\s*points:\s+(\d+)", int),
        "faces": num(r"\n\s*faces:\s+(\d+)", int),
        "cells": num(r"\n\s*cells:\s+(\d+)", int),
        "hexahedra": num(r"\n\s*hexahedra:\s+(\d+)", int),
        "non_orthogonality_max_deg": num(r"Mesh non-orthogonality Max:\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "non_orthogonality_avg_deg": num(r"Mesh non-orthogonality Max:\s*[-+0-9.eE]+\s+average:\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "skewness_max": num(r"Max skewness\s*=\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "aspect_ratio_max": num(r"Max aspect ratio\s*=\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "volume_min_m3": num(r"Min volume\s*=\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "volume_max_m3": num(r"Max volume\s*=\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "volume_total_m3": num(r"Total volume\s*=\s*([-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"),
        "failed_checks": failed if failed is not None else 0,
        "mesh_ok": "Mesh OK." in log,
    }


# --------------------------------------------------------------------------- cell data
def read_cell_data(case_dir: Path, time_name: str = "0") -> tuple[np.ndarray, np.ndarray]:
    """Cell centres (N, 3) and volumes (N,) written by OpenFOAM's own function objects."""
    from foamlib import FoamFieldFile

    tdir = case_dir / time_name
    if not (tdir / "C").exists() or not (tdir / "V").exists():
        run_foam(["postProcess", "-func", "writeCellCentres", "-time", time_name], case_dir, "writeCellCentres")
        run_foam(["postProcess", "-func", "writeCellVolumes", "-time", time_name], case_dir, "writeCellVolumes")
    C = np.asarray(FoamFieldFile(tdir / "C").internal_field, dtype=float)
    V = np.asarray(FoamFieldFile(tdir / "V").internal_field, dtype=float)
    return C.reshape(-1, 3), V.reshape(-1)


def wall_cells(case_dir: Path) -> np.ndarray:
    """Indices of the cells that own a wall face."""
    from foamlib import FoamFile

    owner = np.asarray(FoamFile(case_dir / "constant" / "polyMesh" / "owner")[None])
    cells = []
    for name, d in FoamFile(case_dir / "constant" / "polyMesh" / "boundary")[None]:
        if d["type"] == "wall":
            cells.append(owner[d["startFace"]:d["startFace"] + d["nFaces"]])
    return np.unique(np.concatenate(cells))


def boundary_points(case_dir: Path, patch_prefix: str = "wall") -> np.ndarray:
    """Mesh points on the patches whose name starts with ``patch_prefix``."""
    from foamlib import FoamFile

    poly = case_dir / "constant" / "polyMesh"
    points = np.asarray(FoamFile(poly / "points")[None], dtype=float).reshape(-1, 3)
    faces = FoamFile(poly / "faces")[None]
    if isinstance(faces, tuple) and len(faces) == 2 and np.ndim(faces[0]) == 1:  # binary faceCompactList
        offsets, flat = np.asarray(faces[0]), np.asarray(faces[1])
    else:
        lens = np.array([len(f) for f in faces])
        offsets = np.concatenate([[0], np.cumsum(lens)])
        flat = np.concatenate([np.asarray(f) for f in faces])
    ids = [np.zeros(0, dtype=int)]
    for name, d in FoamFile(poly / "boundary")[None]:
        if name.startswith(patch_prefix):
            a, b = d["startFace"], d["startFace"] + d["nFaces"]
            ids.append(flat[offsets[a]:offsets[b]])
    return points[np.unique(np.concatenate(ids)).astype(int)]


# --------------------------------------------------------------------------- rules
def friction_velocity_mps(case: Case) -> float:
    """Friction velocity of fully developed pipe flow: u_tau = U sqrt(f_D / 8), f_D from fluids.friction.friction_factor (Clamond solution of Colebrook)."""
    from fluids.friction import friction_factor

    fd = friction_factor(Re=case.reynolds, eD=case.layout.pipe.roughness_m / case.diameter_m)
    return case.u_gas_mps * math.sqrt(fd / 8.0)


def particle_volume_m3(d_m: float) -> float:
    """Sphere volume V = pi d^3 / 6."""
    return math.pi * d_m ** 3 / 6.0


def cell_size_rules(case: Case, volumes_m3: np.ndarray, wall_distance_m: np.ndarray, enforce: bool = True) -> dict:
    """Cell/particle volume ratio and y+ range of the first cell centres; raises InputError
    (field named after the mesh numerics to change) when ``enforce`` and a rule fails."""
    m = case.mesh
    vp = particle_volume_m3(case.d_max_m)
    ratio = float(np.min(volumes_m3) / vp)
    nu = case.mu_gas_Pas / case.rho_gas_kgpm3
    u_tau = friction_velocity_mps(case)
    yp = wall_distance_m * u_tau / nu
    out = {"cell_to_particle_volume": ratio, "particle_d_max_m": case.d_max_m,
           "cell_volume_min_m3": float(np.min(volumes_m3)), "cell_volume_max_m3": float(np.max(volumes_m3)),
           "friction_velocity_estimate_mps": u_tau,
           "y_plus_estimate_min": float(np.min(yp)), "y_plus_estimate_max": float(np.max(yp))}
    if enforce:
        src = str(case.path)
        if ratio < m.min_cell_to_particle_volume:
            raise InputError(src, "mesh", f"smallest cell = {ratio:.2f} particle volumes (d = {case.d_max_m * 1e3:g} mm)",
                             f"unresolved CFD-DEM needs cells of at least {m.min_cell_to_particle_volume:g} volumes of the "
                             "largest particle: use fewer cells (cells_across, cells_radial) or longer ones (axial_cell_m, bend_cell_deg)")
        if out["y_plus_estimate_min"] < m.y_plus_min:
            raise InputError(src, "mesh.cells_radial", m.cells_radial,
                             f"first-cell y+ down to {out['y_plus_estimate_min']:.1f} is below the wall-function range "
                             f"[{m.y_plus_min:g}, {m.y_plus_max:g}]: use fewer radial cells or wall_grading > 1")
        if out["y_plus_estimate_max"] > m.y_plus_max:
            raise InputError(src, "mesh.cells_radial", m.cells_radial,
                             f"first-cell y+ up to {out['y_plus_estimate_max']:.1f} is above the wall-function range "
                             f"[{m.y_plus_min:g}, {m.y_plus_max:g}]: use more radial cells or wall_grading < 1")
    return out


# --------------------------------------------------------------------------- the stage
@dataclass
class MeshResult:
    case_dir: Path
    grid: OGrid
    checkmesh: dict
    rules: dict
    wall_stls: list[Path]
    centres_m: np.ndarray
    volumes_m3: np.ndarray
    runtime_s: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return int(len(self.volumes_m3))

    def summary(self) -> dict:
        return {"cells": self.n_cells, "slices": self.grid.n_slices, "checkmesh": self.checkmesh,
                "rules": self.rules, "wall_stls": [p.name for p in self.wall_stls], "runtime_s": self.runtime_s}


def build_mesh(case: Case, case_dir: str | Path, enforce_rules: bool = True,
               stl_dir: str | Path | None = None) -> MeshResult:
    """Generate, run and check the mesh of ``case`` in the OpenFOAM case folder ``case_dir``;
    STL walls go to ``stl_dir`` (default ``case_dir/constant/triSurface``)."""
    case_dir = Path(case_dir)
    t0 = time.perf_counter()
    cl = case.centreline
    grid = build_ogrid(cl, case.diameter_m, case.mesh)
    write_base_system(case_dir)
    write_block_mesh_dict(grid, case_dir / "system" / "blockMeshDict")
    t1 = time.perf_counter()
    run_foam(["blockMesh"], case_dir, "blockMesh")
    t2 = time.perf_counter()
    log = run_foam(["checkMesh"], case_dir, "checkMesh", check=False)
    cm = parse_checkmesh(log)
    if not cm["mesh_ok"]:
        raise FoamError(f"checkMesh reports {cm['failed_checks']} failed checks, see {case_dir / 'log.checkMesh'}")
    (case_dir / "0").mkdir(exist_ok=True)
    C, V = read_cell_data(case_dir, "0")
    t3 = time.perf_counter()
    wc = wall_cells(case_dir)
    _, _, r = cl.project(C[wc])
    rules = cell_size_rules(case, V, case.diameter_m / 2.0 - r, enforce=enforce_rules)
    stl_dir = Path(stl_dir) if stl_dir is not None else case_dir / "constant" / "triSurface"
    stls = write_wall_stls(cl, grid, case.diameter_m, stl_dir, case.mesh.stl_refine)
    t4 = time.perf_counter()
    return MeshResult(case_dir, grid, cm, rules, stls, C, V,
                      {"generate": t1 - t0, "blockMesh": t2 - t1, "check_and_cells": t3 - t2, "stl_and_rules": t4 - t3,
                       "total": t4 - t0})


# --------------------------------------------------------------------------- picture
def plot_geometry(case: Case, grid: OGrid, png: str | Path) -> None:
    """PNG of the line: wall outline (cross-section rings), centreline and segment numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cl = case.centreline
    R = case.diameter_m / 2
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(111, projection="3d")
    s, xyz = cl.sample(case.diameter_m / 4)
    ax.plot(*xyz.T, color="k", lw=1)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    phi = np.linspace(0, 2 * np.pi, 33)
    for g in cl.segments:
        col = colours[g.index % len(colours)]
        n_ring = max(2, int(round((g.s_end_m - g.s_start_m) / (2 * case.diameter_m))) + 1)
        n_line = max(n_ring, int(math.ceil(math.degrees(g.deflection_rad) / 5.0)) + 1)
        ss = np.linspace(g.s_start_m, g.s_end_m, n_line)
        c, _, n1, n2 = exact_frames(cl, ss)
        for ci, a, b in list(zip(c, n1, n2))[::max(1, (n_line - 1) // max(1, n_ring - 1))]:
            ring = ci + R * (np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b)
            ax.plot(*ring.T, color=col, lw=0.8)
        for j in range(0, 32, 8):
            line = c + R * (np.cos(phi[j]) * n1 + np.sin(phi[j]) * n2)
            ax.plot(*line.T, color=col, lw=0.6)
        mid = cl.point(np.array([0.5 * (g.s_start_m + g.s_end_m)]))[0]
        ax.text(*(mid + np.array([0, 0, 2.2 * R])), f"{g.index}: {g.kind}", color=col, fontsize=10, weight="bold")
    lo, hi = xyz.min(axis=0) - 2 * R, xyz.max(axis=0) + 2 * R
    ctr, half = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(ctr[0] - half, ctr[0] + half)
    ax.set_ylim(ctr[1] - half, ctr[1] + half)
    ax.set_zlim(ctr[2] - half, ctr[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m, up)")
    ax.set_title(f"{case.name}: {grid.n_cells} cells, {grid.n_slices} slices, D = {case.diameter_m * 1e3:g} mm")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
