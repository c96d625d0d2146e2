"""CFD-DEM case definition (docs/formats.md section 4): a layout plus the numerics of one run.

A case TOML refers to a layout file (read with :func:`predictor.layout.load_layout`) and adds
what the CFD-DEM stage needs on top: the fraction of the layout's solids feed that is actually
inserted, the material file, and the numerics of the mesh, the gas solve and the DEM run.
Everything is validated here; bad input raises :class:`predictor.validation.InputError`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from predictor.layout import Centreline, Layout, layout_to_dict, load_layout
from predictor.validation import Fields, InputError, check_format_version, read_toml

CASE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class MeshNumerics:
    """O-grid resolution and the cell-size rules for unresolved coupling."""

    cells_across: int = 6            # cells along each side of the O-grid core square (4x around the wall)
    cells_radial: int = 4            # cells in the ring between the core and the wall
    core_fraction: float = 0.55      # core square corner radius / pipe radius
    wall_grading: float = 1.0        # radial expansion ratio last/first ring cell (< 1 refines at the wall)
    axial_cell_m: float = 0.01       # target axial cell length on the centreline
    bend_cell_deg: float = 6.0       # largest bend angle of one axial cell layer, deg
    slice_length_m: float = 0.1      # axial length of the cellZone slices (two-way coupling sources)
    stl_refine: int = 2              # STL facets per CFD wall face edge (CFD wall points are STL vertices)
    min_cell_to_particle_volume: float = 3.0  # CFD cell volume / largest particle volume (CFDEM rule)
    y_plus_min: float = 30.0         # wall-function range for the first cell centre
    y_plus_max: float = 300.0


@dataclass(frozen=True)
class GasNumerics:
    """Steady RANS (simpleFoam, realizable k-epsilon, wall functions) controls."""

    turbulence_model: str = "realizableKE"
    wall_function: str = "nutUSpaldingWallFunction"  # nut at walls; or "nutkWallFunction"
    turbulence_intensity: float = 0.05      # inlet k = 1.5 (I U)^2
    mixing_length_over_D: float = 0.07      # inlet epsilon = C_mu^0.75 k^1.5 / (0.07 D)
    max_iterations: int = 1500
    residual_p: float = 1e-4                # initial-residual targets (all must hold)
    residual_U: float = 1e-5
    residual_k_epsilon: float = 1e-3
    dp_window_iterations: int = 40          # pressure-drop stationarity window
    dp_rel_tolerance: float = 1e-3          # max relative change of the window mean between windows
    min_iterations: int = 80
    consistent: bool = True                 # SIMPLEC (then p is not under-relaxed)
    relax_p: float = 0.3                    # used only when consistent = false
    relax_U: float = 0.9
    relax_k_epsilon: float = 0.9
    n_procs: int = 1


@dataclass(frozen=True)
class DemNumerics:
    """Particle run controls (read by ``cfd_dem_cases.dem``)."""

    duration_s: float = 1.0                 # simulated time
    log_start_s: float = 0.2                # collisions are logged from here on
    timestep_s: float | None = None         # None: chosen by cfd_dem_cases.timestep
    coupling_interval_steps: int = 100      # DEM steps per CFD coupling exchange
    max_particles: int | None = None        # cap on the number inserted
    two_way_coupling: bool | str = "auto"   # feed drag back to the gas (resolve_with_sources); "auto": see dem.choose_coupling
    seed: int = 1
    extra: dict = field(default_factory=dict)  # free-form options for the DEM engineer's code


@dataclass(frozen=True)
class Case:
    path: Path
    name: str
    layout_path: Path
    layout: Layout
    material_path: Path | None
    feed_fraction: float
    mesh: MeshNumerics
    gas: GasNumerics
    dem: DemNumerics

    @cached_property
    def centreline(self) -> Centreline:
        return self.layout.centreline()

    @property
    def diameter_m(self) -> float:
        return self.layout.pipe.diameter_m

    @property
    def d_max_m(self) -> float:
        """Largest particle diameter (upper edge of the largest size class)."""
        return float(self.layout.solids.psd.edges_m[-1])

    @property
    def u_gas_mps(self) -> float:
        return float(self.layout.inlet_gas_velocity_mps())

    @property
    def rho_gas_kgpm3(self) -> float:
        """Gas density at the stated pressure (incompressible solve)."""
        return float(self.layout.gas.density_kgpm3())

    @property
    def mu_gas_Pas(self) -> float:
        return float(self.layout.gas.viscosity_Pas)

    @property
    def reynolds(self) -> float:
        """Pipe Reynolds number Re = rho U D / mu."""
        return self.rho_gas_kgpm3 * self.u_gas_mps * self.diameter_m / self.mu_gas_Pas

    @property
    def solids_feed_kgps(self) -> float:
        """Solids mass flow actually inserted by the DEM: feed_fraction * layout mass flow."""
        return self.feed_fraction * self.layout.solids.mass_flow_kgps

    def to_dict(self) -> dict:
        d = {"format_version": CASE_FORMAT_VERSION, "name": self.name, "path": str(self.path),
             "layout_path": str(self.layout_path),
             "material_path": str(self.material_path) if self.material_path else None,
             "feed_fraction": self.feed_fraction,
             "mesh": asdict(self.mesh), "gas": asdict(self.gas), "dem": asdict(self.dem),
             "layout": layout_to_dict(self.layout)}
        return d


def _dataclass_from(cls, f: Fields, spec: dict[str, tuple]) -> Any:
    """Read every field of ``spec`` {name: (kind, kwargs)} with defaults from ``cls``."""
    defaults = cls()
    values = {}
    for key, (kind, kw) in spec.items():
        default = getattr(defaults, key)
        if kind == "int":
            values[key] = f.integer(key, default=default, **kw)
        elif kind == "num":
            values[key] = f.number(key, default=default, **kw)
        elif kind == "choice":
            values[key] = f.choice(key, kw["options"], default=default)
        elif kind == "bool":
            v = f.raw(key, default)
            if not isinstance(v, bool):
                raise f.error(key, v, "must be true or false")
            values[key] = v
    return values


_MESH_SPEC = {
    "cells_across": ("int", dict(lo=2, hi=64)),
    "cells_radial": ("int", dict(lo=1, hi=64)),
    "core_fraction": ("num", dict(lo=0.3, hi=0.8)),
    "wall_grading": ("num", dict(lo=0.1, hi=10.0)),
    "axial_cell_m": ("num", dict(lo=1e-4, hi=10.0, unit="m")),
    "bend_cell_deg": ("num", dict(lo=0.5, hi=15.0, unit="deg")),
    "slice_length_m": ("num", dict(lo=1e-3, hi=1e3, unit="m")),
    "stl_refine": ("int", dict(lo=1, hi=16)),
    "min_cell_to_particle_volume": ("num", dict(lo=0.0, hi=1e6)),
    "y_plus_min": ("num", dict(lo=0.0, hi=1e4)),
    "y_plus_max": ("num", dict(lo=1.0, hi=1e5)),
}

_GAS_SPEC = {
    "turbulence_model": ("choice", dict(options=("realizableKE", "kEpsilon"))),
    "wall_function": ("choice", dict(options=("nutUSpaldingWallFunction", "nutkWallFunction"))),
    "turbulence_intensity": ("num", dict(lo=0.001, hi=0.3)),
    "mixing_length_over_D": ("num", dict(lo=0.001, hi=1.0)),
    "max_iterations": ("int", dict(lo=10, hi=100000)),
    "residual_p": ("num", dict(lo=1e-12, hi=1.0)),
    "residual_U": ("num", dict(lo=1e-12, hi=1.0)),
    "residual_k_epsilon": ("num", dict(lo=1e-12, hi=1.0)),
    "dp_window_iterations": ("int", dict(lo=5, hi=10000)),
    "dp_rel_tolerance": ("num", dict(lo=1e-8, hi=0.5)),
    "min_iterations": ("int", dict(lo=0, hi=100000)),
    "consistent": ("bool", {}),
    "relax_p": ("num", dict(lo=0.01, hi=1.0)),
    "relax_U": ("num", dict(lo=0.01, hi=1.0)),
    "relax_k_epsilon": ("num", dict(lo=0.01, hi=1.0)),
    "n_procs": ("int", dict(lo=1, hi=64)),
}


def parse_case(table: dict, source: str, base_dir: Path) -> Case:
    """Validate a case table (as read from TOML); paths are relative to ``base_dir``."""
    f = Fields(table, source)
    check_format_version(f, (CASE_FORMAT_VERSION,))
    name = f.string("name", default=Path(source).stem)
    layout_rel = f.string("layout")
    layout_path = (base_dir / layout_rel).resolve()
    if not layout_path.is_file():
        raise f.error("layout", layout_rel, f"layout file not found ({layout_path})")
    layout = load_layout(layout_path)
    feed = f.number("feed_fraction", lo=0.0, hi=1.0, lo_open=True, default=1.0)

    mat = f.string("material", default=None)
    if mat is not None:
        material_path = (base_dir / mat).resolve()
        if not material_path.is_file():
            raise f.error("material", mat, f"material file not found ({material_path})")
    else:
        material_path = layout.material_path
        if material_path is not None and not Path(material_path).is_file():
            raise InputError(str(layout_path), "material", str(material_path),
                             "material file named by the layout not found; set 'material' in the case file")

    mf = f.sub("mesh", required=False) or Fields({}, source, "mesh")
    mesh = MeshNumerics(**_dataclass_from(MeshNumerics, mf, _MESH_SPEC))
    mf.reject_unknown()
    if mesh.y_plus_max <= mesh.y_plus_min:
        raise mf.error("y_plus_max", mesh.y_plus_max, f"must exceed y_plus_min ({mesh.y_plus_min:g})")

    gf = f.sub("gas", required=False) or Fields({}, source, "gas")
    gas = GasNumerics(**_dataclass_from(GasNumerics, gf, _GAS_SPEC))
    gf.reject_unknown()
    if gas.min_iterations > gas.max_iterations:
        if gf.has("min_iterations"):
            raise gf.error("min_iterations", gas.min_iterations,
                           f"must not exceed max_iterations ({gas.max_iterations}): the stopping test could never pass")
        gas = replace(gas, min_iterations=gas.max_iterations)   # the default floor of 80 under a short budget

    df = f.sub("dem", required=False) or Fields({}, source, "dem")
    duration = df.number("duration_s", lo=0.0, hi=1e4, lo_open=True, default=DemNumerics.duration_s, unit="s")
    log_start = df.number("log_start_s", lo=0.0, hi=1e4, default=DemNumerics.log_start_s, unit="s")
    if log_start >= duration:
        raise df.error("log_start_s", log_start, f"must be below duration_s ({duration:g} s)")
    dt = df.number("timestep_s", lo=0.0, hi=1e-2, lo_open=True, default=None, unit="s")
    cpl = df.integer("coupling_interval_steps", lo=1, hi=10**6, default=DemNumerics.coupling_interval_steps)
    maxp = df.raw("max_particles", None)
    if maxp is not None and (isinstance(maxp, bool) or not isinstance(maxp, int) or maxp < 1):
        raise df.error("max_particles", maxp, "must be a positive integer")
    two_way = df.raw("two_way_coupling", "auto")
    if not (isinstance(two_way, bool) or two_way == "auto"):
        raise df.error("two_way_coupling", two_way,
                       "must be true, false or \"auto\" (two-way when the momentum coupling parameter exceeds 0.1)")
    seed = df.integer("seed", lo=0, hi=2**31 - 1, default=1)
    extra = df.raw("extra", {})
    if not isinstance(extra, dict):
        raise df.error("extra", extra, "must be a table")
    df.reject_unknown()
    dem = DemNumerics(duration, log_start, dt, cpl, maxp, two_way, seed, dict(extra))
    f.reject_unknown()

    case = Case(Path(source), name, layout_path, layout, material_path, feed, mesh, gas, dem)
    check_case_geometry(case)
    from .dem import DemSettings

    DemSettings.from_case(case)     # dem.extra checked here, so `cfd-dem mesh` and `gas` refuse a typo too
    return case


def load_case(path: str | Path) -> Case:
    """Read and validate a case TOML file (docs/formats.md section 4)."""
    path = Path(path)
    return parse_case(read_toml(path), str(path), path.parent)


def check_case_geometry(case: Case) -> None:
    """Mesh-specific geometry checks on top of the layout's own (R/D >= 1, fold-back).

    The O-grid needs the bend's inner wall to stay away from the bend axis (R/D >= 1) and a
    sensible axial cell length. The cell-size rules (cell/particle volume, y+) are checked
    on the generated mesh itself, see :mod:`cfd_dem_cases.mesh`.
    """
    D = case.diameter_m
    m = case.mesh
    for g in case.centreline.segments:
        if g.kind == "bend" and g.radius_m < D * (1.0 - 1e-9):
            raise InputError(str(case.layout_path), f"segments[{g.index}].radius_m", g.radius_m,
                             f"the O-grid mesh needs R/D >= 1 (R >= {D:g} m)")
    if m.axial_cell_m > 20 * D:
        raise InputError(str(case.path), "mesh.axial_cell_m", m.axial_cell_m,
                         f"must be at most 20 pipe diameters ({20 * D:g} m)")
    if case.dem.max_particles is not None and case.dem.max_particles > 5_000_000:
        raise InputError(str(case.path), "dem.max_particles", case.dem.max_particles, "at most 5e6")
