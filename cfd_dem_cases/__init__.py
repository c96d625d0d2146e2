"""Stage 1: small unresolved CFD-DEM cases (OpenFOAM gas, LIGGGHTS particles) that log every collision.

Public API of the OpenFOAM part::

    case = load_case("cfd_dem_cases/cases/smoke.toml")
    mesh = build_mesh(case, "out/openfoam")              # blockMesh O-grid + checks + STL walls
    result, summary = run_gas_stage(case, "out", mesh=mesh)  # simpleFoam + gas_field.npz
    gas = GasField("out/gas_field.npz"); gas.velocity_mps(xyz)
    resolve_with_sources("out/openfoam", slice_forces_N)  # two-way coupling re-solve

and of the particle part::

    run_particles(case, "out/gas_field.npz", wall_stls, "out")  # LIGGGHTS + collision log
    choose_coupling(case)      # one-way or two-way, and why
    case_time_step(case)       # DEM step and its Rayleigh/Hertz limits (refuses an unsafe step)
"""
from .case import Case, DemNumerics, GasNumerics, MeshNumerics, load_case
from .gas import (GasError, GasField, GasResult, resolve_with_sources, run_gas_stage, solve_gas,
                  start_gas_solver, write_slice_sources)
from .geometry import build_ogrid, exact_frames, read_stl, write_wall_stls
from .mesh import FoamError, MeshResult, build_mesh
from .dem import DemRunError, DemSettings, case_time_step, choose_coupling, run_particles

__all__ = [
    "Case", "DemNumerics", "GasNumerics", "MeshNumerics", "load_case",
    "GasError", "GasField", "GasResult", "resolve_with_sources", "run_gas_stage", "solve_gas",
    "write_slice_sources", "start_gas_solver", "build_ogrid", "exact_frames", "read_stl", "write_wall_stls",
    "FoamError", "MeshResult", "build_mesh",
    "DemRunError", "DemSettings", "case_time_step", "choose_coupling", "run_particles",
]
