"""Conveying-line layout: pipe, gas and solids inlet conditions, and the ordered segments.

One layout file drives both the 1D predictor and the CFD-DEM case generator, so it describes
the geometry fully: :meth:`Layout.centreline` turns the segments into a 3D centreline
(z up, gravity along -z). Format: docs/formats.md section 1.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .validation import Fields, InputError, check_format_version, read_toml

G_MPS2 = 9.80665
R_AIR_JPKGK = 287.05
_INCLINATION_TOL_DEG = 0.5
# degenerate geometry (docs/formats.md section 1): a straight shorter than a tenth of the pipe
# diameter, or a bend of less than 1 deg, is no segment the 1D flow or the machine functions can
# resolve (the 1D integration over it has no steps; the bend laws are fitted at 30-180 deg)
MIN_STRAIGHT_OVER_D = 0.1
MIN_DEFLECTION_DEG = 1.0
# extra stations (`predictor run --station-spacing`): at most this many along the line, and no
# spacing longer than the line (it would add no station)
MAX_STATIONS = 10_000


def check_station_spacing(layout: "Layout", spacing_m: float | None, field: str = "--station-spacing",
                          file: str = "<command line>") -> None:
    """Extra stations every ``spacing_m`` along the line: at most MAX_STATIONS of them (each is a chunk
    of the Monte Carlo), and no spacing longer than the line."""
    if spacing_m is None:
        return
    L = layout.centreline().length_m
    lo = L / MAX_STATIONS
    if not (isinstance(spacing_m, (int, float)) and math.isfinite(spacing_m) and lo <= spacing_m <= L):
        raise InputError(file, field, spacing_m,
                         f"must be in [{lo:.4g}, {L:.4g}] m for this line of {L:.4g} m ({layout.source}): "
                         f"at most {MAX_STATIONS} stations, and no spacing longer than the line")


# --------------------------------------------------------------------------- gas properties
def air_viscosity_Pas(T_K: float) -> float:
    """Dynamic viscosity of air, Sutherland's law: mu = 1.716e-5 (T/273.15)^1.5 (273.15+110.4)/(T+110.4) (White, Viscous Fluid Flow)."""
    return 1.716e-5 * (T_K / 273.15) ** 1.5 * (273.15 + 110.4) / (T_K + 110.4)


# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Pipe:
    diameter_m: float
    roughness_m: float

    @property
    def area_m2(self) -> float:
        return math.pi * self.diameter_m ** 2 / 4.0


@dataclass(frozen=True)
class Gas:
    pressure_Pa: float
    pressure_at: str  # "inlet" | "outlet"
    temperature_K: float
    viscosity_Pas: float
    gas_constant_JpkgK: float
    superficial_velocity_mps: float | None = None  # at the inlet
    mass_flow_kgps: float | None = None

    def density_kgpm3(self, pressure_Pa: float | None = None) -> float:
        """Ideal gas: rho = P / (R_s T)."""
        p = self.pressure_Pa if pressure_Pa is None else pressure_Pa
        return p / (self.gas_constant_JpkgK * self.temperature_K)


@dataclass(frozen=True)
class PSD:
    """Size classes (edges in m) and the mass fraction in each class (sums to 1)."""

    edges_m: tuple[float, ...]
    mass_fractions: tuple[float, ...]

    @property
    def n_classes(self) -> int:
        return len(self.mass_fractions)

    @property
    def mid_m(self) -> np.ndarray:
        """Geometric mid-point of each class, m."""
        e = np.asarray(self.edges_m)
        return np.sqrt(e[:-1] * e[1:])


@dataclass(frozen=True)
class Solids:
    mass_flow_kgps: float
    psd: PSD
    feed_velocity_ratio: float = 0.1  # particle velocity at the feed point / gas velocity


@dataclass(frozen=True)
class Outlet:
    """What the particles hit when they leave the line (a cyclone body, a silo wall, a target
    plate): one wall impact at ``impact_velocity_ratio`` times their outlet velocity (0: none)."""

    impact_velocity_ratio: float = 0.0
    target: str = "none"


@dataclass(frozen=True)
class Straight:
    length_m: float
    inclination_deg: float | None = None  # None: follows from the previous bends
    kind: str = "straight"


@dataclass(frozen=True)
class Bend:
    deflection_deg: float
    radius_m: float
    plane: str  # "horizontal" | "up" | "down"
    turn: str = "left"  # for horizontal bends
    heading_deg: float | None = None  # only for up/down bends starting from a vertical pipe
    kind: str = "bend"


@dataclass(frozen=True)
class Layout:
    name: str
    pipe: Pipe
    gas: Gas
    solids: Solids
    segments: tuple
    heading_deg: float = 0.0
    material_path: Path | None = None
    machine_functions_path: Path | None = None
    source: str = "<layout>"
    outlet: Outlet = Outlet()

    @property
    def length_m(self) -> float:
        return self.centreline().length_m

    def inlet_gas_velocity_mps(self, inlet_pressure_Pa: float | None = None) -> float:
        """Superficial gas velocity at the inlet (from mass flow if that was given)."""
        if self.gas.superficial_velocity_mps is not None:
            return self.gas.superficial_velocity_mps
        p = self.gas.pressure_Pa if inlet_pressure_Pa is None else inlet_pressure_Pa
        return self.gas.mass_flow_kgps / (self.gas.density_kgpm3(p) * self.pipe.area_m2)

    def gas_mass_flow_kgps(self, inlet_pressure_Pa: float | None = None) -> float:
        if self.gas.mass_flow_kgps is not None:
            return self.gas.mass_flow_kgps
        p = self.gas.pressure_Pa if inlet_pressure_Pa is None else inlet_pressure_Pa
        return self.gas.superficial_velocity_mps * self.gas.density_kgpm3(p) * self.pipe.area_m2

    def centreline(self) -> "Centreline":
        """The 3D centreline (:func:`build_centreline`), built once per layout object and kept: the layout
        is frozen, so its geometry cannot change, and one ``predictor run`` asks for it a dozen times
        (each build and fold-back check about 15 ms on the 1 km line). It travels with the layout when
        pickled (the picture workers need no rebuild); ``dataclasses.replace`` gives a new, empty cache."""
        cl = self.__dict__.get("_centreline")
        if cl is None:
            cl = build_centreline(self)
            object.__setattr__(self, "_centreline", cl)   # a cache beside the frozen fields (not one of them)
        return cl


# --------------------------------------------------------------------------- centreline
@dataclass(frozen=True)
class SegmentGeometry:
    """One segment of the 3D centreline. Bends are circular arcs."""

    index: int
    kind: str
    s_start_m: float
    s_end_m: float
    start_m: np.ndarray
    end_m: np.ndarray
    t_start: np.ndarray
    t_end: np.ndarray
    centre_m: np.ndarray | None = None
    radius_m: float | None = None
    normal: np.ndarray | None = None  # unit, from the bend start towards the centre
    deflection_rad: float = 0.0

    @property
    def length_m(self) -> float:
        return self.s_end_m - self.s_start_m

    def point(self, s_local_m: np.ndarray) -> np.ndarray:
        s = np.asarray(s_local_m, dtype=float)[..., None]
        if self.kind == "straight":
            return self.start_m + s * self.t_start
        phi = s / self.radius_m
        return self.start_m + self.radius_m * (np.sin(phi) * self.t_start + (1.0 - np.cos(phi)) * self.normal)

    def tangent(self, s_local_m: np.ndarray) -> np.ndarray:
        s = np.asarray(s_local_m, dtype=float)[..., None]
        if self.kind == "straight":
            return np.broadcast_to(self.t_start, s.shape[:-1] + (3,)).copy()
        phi = s / self.radius_m
        return np.cos(phi) * self.t_start + np.sin(phi) * self.normal

    def inclination_rad(self, s_local_m: np.ndarray) -> np.ndarray:
        """Angle of the local direction above horizontal, rad."""
        return np.arcsin(np.clip(self.tangent(s_local_m)[..., 2], -1.0, 1.0))


@dataclass(frozen=True)
class Centreline:
    segments: tuple[SegmentGeometry, ...]
    diameter_m: float

    @property
    def length_m(self) -> float:
        return self.segments[-1].s_end_m

    @property
    def s_edges_m(self) -> np.ndarray:
        return np.array([self.segments[0].s_start_m] + [g.s_end_m for g in self.segments])

    def segment_index(self, s_m) -> np.ndarray:
        s = np.asarray(s_m, dtype=float)
        idx = np.searchsorted(self.s_edges_m, s, side="right") - 1
        return np.clip(idx, 0, len(self.segments) - 1)

    def _per_segment(self, s_m, method: str) -> np.ndarray:
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        idx = self.segment_index(s)
        out = np.empty(s.shape + (3,))
        for k in np.unique(idx):
            g = self.segments[k]
            m = idx == k
            out[m] = getattr(g, method)(s[m] - g.s_start_m)
        return out.reshape(np.shape(s_m) + (3,))

    def point(self, s_m) -> np.ndarray:
        """Centreline position at arc length s, m."""
        return self._per_segment(s_m, "point")

    def tangent(self, s_m) -> np.ndarray:
        return self._per_segment(s_m, "tangent")

    def frame(self, s_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tangent and two unit normals at s. The normals are rotation-minimising along the
        line (parallel transport), so a swept cross-section does not twist."""
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        order = np.argsort(s)
        # parallel-transport a reference normal through a fine sampling of the whole line
        grid = np.union1d(np.linspace(0.0, self.length_m, 2001), s)
        t = self.tangent(grid)
        n = _initial_normal(t[0])
        normals = np.empty_like(t)
        normals[0] = n
        for i in range(1, len(grid)):
            n = n - np.dot(n, t[i]) * t[i]
            n /= np.linalg.norm(n)
            normals[i] = n
        pos = np.searchsorted(grid, s[order])
        n1 = np.empty((len(s), 3))
        n1[order] = normals[pos]
        tt = self.tangent(s)
        n2 = np.cross(tt, n1)
        shape = np.shape(s_m) + (3,)
        return tt.reshape(shape), n1.reshape(shape), n2.reshape(shape)

    def sample(self, ds_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths (including every segment end) and positions every ds or closer."""
        pieces = []
        for g in self.segments:
            n = max(2, int(math.ceil(g.length_m / ds_m)) + 1)
            pieces.append(np.linspace(g.s_start_m, g.s_end_m, n))
        s = np.unique(np.concatenate(pieces))
        return s, self.point(s)

    def project(self, xyz_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest centreline point of each position: (arc length s_m, segment index, distance r_m)."""
        p = np.atleast_2d(np.asarray(xyz_m, dtype=float))
        best_s = np.full(len(p), np.nan)
        best_r = np.full(len(p), np.inf)
        best_k = np.zeros(len(p), dtype=np.int32)
        for g in self.segments:
            if g.kind == "straight":
                u = np.clip((p - g.start_m) @ g.t_start, 0.0, g.length_m)
            else:
                rel = p - g.centre_m
                axis = np.cross(g.t_start, g.normal)  # rotation axis of the arc
                rel_plane = rel - np.outer(rel @ axis, axis)
                a = -g.normal  # from centre to start point
                ang = np.arctan2(rel_plane @ g.t_start, rel_plane @ a)
                u = np.clip(ang, 0.0, g.deflection_rad) * g.radius_m
            r = np.linalg.norm(p - g.point(u), axis=1)
            better = r < best_r - 1e-15
            best_r = np.where(better, r, best_r)
            best_s = np.where(better, g.s_start_m + u, best_s)
            best_k = np.where(better, g.index, best_k)
        shape = np.shape(xyz_m)[:-1]
        return best_s.reshape(shape), best_k.reshape(shape), best_r.reshape(shape)


def _initial_normal(t: np.ndarray) -> np.ndarray:
    ref = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = ref - np.dot(ref, t) * t
    return n / np.linalg.norm(n)


def _direction(heading_deg: float, inclination_deg: float) -> np.ndarray:
    h, i = math.radians(heading_deg), math.radians(inclination_deg)
    return np.array([math.cos(i) * math.cos(h), math.cos(i) * math.sin(h), math.sin(i)])


def build_centreline(layout: Layout) -> Centreline:
    """Turn segments into a 3D centreline; checks inclinations, bend planes and fold-back."""
    file = layout.source
    D = layout.pipe.diameter_m
    first_incl = 0.0
    if layout.segments and isinstance(layout.segments[0], Straight) and layout.segments[0].inclination_deg is not None:
        first_incl = layout.segments[0].inclination_deg
    t = _direction(layout.heading_deg, first_incl)
    heading = np.array([math.cos(math.radians(layout.heading_deg)), math.sin(math.radians(layout.heading_deg)), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    pos = np.zeros(3)
    s = 0.0
    geoms = []
    for k, seg in enumerate(layout.segments):
        if isinstance(seg, Straight):
            if seg.inclination_deg is not None:
                incl_now = math.degrees(math.asin(max(-1.0, min(1.0, t[2]))))
                if abs(incl_now - seg.inclination_deg) > _INCLINATION_TOL_DEG:
                    raise InputError(file, f"segments[{k}].inclination_deg", seg.inclination_deg,
                                     f"must agree with the direction the previous bends give ({incl_now:.2f} deg), or be left out")
            end = pos + seg.length_m * t
            geoms.append(SegmentGeometry(k, "straight", s, s + seg.length_m, pos.copy(), end, t.copy(), t.copy()))
            pos, s = end, s + seg.length_m
        else:
            theta = math.radians(seg.deflection_deg)
            if seg.plane == "horizontal":
                if abs(t[2]) > 1e-9:
                    raise InputError(file, f"segments[{k}].plane", seg.plane,
                                     "a horizontal-plane bend needs a horizontal pipe before it; use 'up' or 'down'")
                n = np.cross(z, t)
                n /= np.linalg.norm(n)
                if seg.turn == "right":
                    n = -n
            else:
                sign = 1.0 if seg.plane == "up" else -1.0
                perp = z - np.dot(z, t) * t
                if np.linalg.norm(perp) >= 1e-9 and seg.heading_deg is not None:
                    raise InputError(file, f"segments[{k}].heading_deg", seg.heading_deg,
                                     "applies only to a bend that starts from a vertical pipe (it sets the horizontal "
                                     "direction the bend turns towards); the pipe before this bend is not vertical, "
                                     "so its direction follows from that pipe: leave heading_deg out")
                if np.linalg.norm(perp) < 1e-9:  # vertical pipe: turn towards the heading
                    if (t[2] > 0 and seg.plane == "up") or (t[2] < 0 and seg.plane == "down"):
                        raise InputError(file, f"segments[{k}].plane", seg.plane,
                                         "the pipe before this bend is already vertical in that direction; "
                                         "a bend from vertical-up turns 'down', from vertical-down turns 'up'")
                    h = heading if seg.heading_deg is None else np.array(
                        [math.cos(math.radians(seg.heading_deg)), math.sin(math.radians(seg.heading_deg)), 0.0])
                    n = h.copy()
                else:
                    n = sign * perp / np.linalg.norm(perp)
            R = seg.radius_m
            L = R * theta
            g = SegmentGeometry(k, "bend", s, s + L, pos.copy(), np.zeros(3), t.copy(), np.zeros(3),
                                centre_m=pos + R * n, radius_m=R, normal=n, deflection_rad=theta)
            end = g.point(np.array(L))
            t_end = g.tangent(np.array(L))
            t_end /= np.linalg.norm(t_end)
            g = SegmentGeometry(k, "bend", s, s + L, pos.copy(), end, t.copy(), t_end,
                                centre_m=pos + R * n, radius_m=R, normal=n, deflection_rad=theta)
            geoms.append(g)
            pos, s, t = end, s + L, t_end
        if np.hypot(t[0], t[1]) > 1e-6:
            heading = np.array([t[0], t[1], 0.0]) / np.hypot(t[0], t[1])
    cl = Centreline(tuple(geoms), D)
    _check_fold_back(cl, file)
    return cl


def _check_fold_back(cl: Centreline, file: str) -> None:
    """The pipe must not run back into itself: centreline points of segments that are not
    neighbours must stay more than one diameter apart."""
    D = cl.diameter_m
    ds = max(D / 4.0, cl.length_m / 20000.0)
    s, xyz = cl.sample(ds)
    idx = cl.segment_index(s)
    from scipy.spatial import cKDTree

    tree = cKDTree(xyz)
    pairs = tree.query_pairs(r=D * 0.999, output_type="ndarray")
    if len(pairs) == 0:
        return
    arc_gap = np.abs(s[pairs[:, 0]] - s[pairs[:, 1]])
    # points close along the line are trivially close in space; fold-back means close in
    # space but far along the line
    bad = arc_gap > math.pi * D
    if np.any(bad):
        i, j = pairs[bad][0]
        a, b = sorted((int(idx[i]), int(idx[j])))
        raise InputError(file, f"segments[{b}]", f"passes within {np.linalg.norm(xyz[i]-xyz[j])*1e3:.1f} mm of segments[{a}]",
                         f"the line folds back into itself: centrelines of separate segments must stay more than one pipe diameter ({D*1e3:g} mm) apart")


# --------------------------------------------------------------------------- parsing
def _parse_psd(f: Fields) -> PSD:
    edges = f.numbers("edges_m", lo=1e-7, hi=1.0, min_len=2, unit="m")
    for i in range(1, len(edges)):
        if edges[i] <= edges[i - 1]:
            raise InputError(f.file, f"{f.name('edges_m')}[{i}]", edges[i], "edges must increase strictly")
    dist = f.choice("distribution", ("explicit", "lognormal", "rosin_rammler"), default="explicit")
    n = len(edges) - 1
    if dist == "explicit":
        w = f.numbers("mass_fractions", lo=0.0, hi=1.0, min_len=1)
        if len(w) != n:
            raise f.error("mass_fractions", w, f"needs one fraction per class: {n} values for {n + 1} edges")
        total = sum(w)
        if abs(total - 1.0) > 1e-6:
            raise f.error("mass_fractions", w, f"must sum to 1 (sum is {total:.6g})")
    else:
        e = np.asarray(edges, float)
        if dist == "lognormal":
            from scipy.special import ndtr   # the lognormal cdf Phi(ln(x / d50) / ln(gsd)), without scipy.stats' import

            d50 = f.number("d50_m", lo=1e-7, hi=1.0, lo_open=True, unit="m")
            gsd = f.number("geometric_std", lo=1.0, hi=10.0, lo_open=True)
            with np.errstate(divide="ignore"):
                cdf = ndtr(np.log(e / d50) / math.log(gsd))
        else:
            d63 = f.number("d63_m", lo=1e-7, hi=1.0, lo_open=True, unit="m")
            spread = f.number("spread", lo=0.1, hi=50.0)
            cdf = 1.0 - np.exp(-(e / d63) ** spread)
        mass = np.diff(cdf)
        if mass.sum() < 1e-3:
            raise f.error("edges_m", edges, f"the {dist} distribution puts less than 0.1 % of the mass inside these edges")
        w = list(mass)
    total = float(np.sum(w))
    w = [float(x) / total for x in w]
    f.reject_unknown()
    return PSD(tuple(edges), tuple(w))


def _parse_segment(f: Fields, k: int, D: float) -> Straight | Bend:
    kind = f.choice("kind", ("straight", "bend"))
    if kind == "straight":
        L = f.number("length_m", lo=MIN_STRAIGHT_OVER_D * D * (1.0 - 1e-12), hi=1e5,
                     unit=f"m (at least {MIN_STRAIGHT_OVER_D:g} pipe diameter, {MIN_STRAIGHT_OVER_D * D:g} m: a shorter "
                          "straight is no segment the 1D flow can resolve; leave it out)")
        incl = f.number("inclination_deg", lo=-90.0, hi=90.0, default=None, unit="deg")
        f.reject_unknown()
        return Straight(L, incl)
    has_defl, has_elbow = f.has("deflection_deg"), f.has("elbow_angle_deg")
    if has_defl and has_elbow:
        raise f.error("elbow_angle_deg", f.table["elbow_angle_deg"],
                      "give either deflection_deg (change of flow direction) or elbow_angle_deg (angle between the legs, = 180 - deflection), not both")
    if has_elbow:
        elbow = f.number("elbow_angle_deg", lo=0.0, hi=180.0 - MIN_DEFLECTION_DEG, unit="deg (a deflection of at "
                         f"least {MIN_DEFLECTION_DEG:g} deg; a straighter bend is a straight)")
        deflection = 180.0 - elbow
    else:
        deflection = f.number("deflection_deg", lo=MIN_DEFLECTION_DEG, hi=180.0,
                              unit=f"deg (a bend of less than {MIN_DEFLECTION_DEG:g} deg is a straight)")
    has_rd, has_rm = f.has("radius_over_D"), f.has("radius_m")
    if has_rd == has_rm:
        raise f.error("radius_over_D", f.table.get("radius_over_D"),
                      "give exactly one of radius_over_D (>= 1) or radius_m (>= pipe diameter)")
    if has_rd:
        R = f.number("radius_over_D", lo=1.0, hi=1000.0) * D
    else:
        R = f.number("radius_m", lo=D, hi=1000.0 * D, unit="m (at least the pipe diameter, R/D >= 1)")
    plane = f.choice("plane", ("horizontal", "up", "down"))
    if plane != "horizontal" and f.has("turn"):
        raise f.error("turn", f.table["turn"],
                      f"applies only to plane = 'horizontal' bends; a '{plane}' bend turns the flow {plane}ward in "
                      "the vertical plane of the pipe: leave turn out")
    if plane == "horizontal" and f.has("heading_deg"):
        raise f.error("heading_deg", f.table["heading_deg"],
                      "applies only to an 'up' or 'down' bend that starts from a vertical pipe; a horizontal bend "
                      "turns from the pipe's own heading by turn = 'left' or 'right': leave heading_deg out")
    turn = f.choice("turn", ("left", "right"), default="left")
    heading = f.number("heading_deg", lo=-360.0, hi=360.0, default=None, unit="deg")
    f.reject_unknown()
    return Bend(deflection, R, plane, turn, heading)


def parse_layout(table: dict, source: str = "<layout>", base_dir: Path | None = None) -> Layout:
    """Validate a layout table (as read from TOML) and build a :class:`Layout`."""
    f = Fields(table, source)
    check_format_version(f)
    name = f.string("name", default=Path(source).stem)
    heading = f.number("heading_deg", lo=-360.0, hi=360.0, default=0.0, unit="deg")
    base = base_dir if base_dir is not None else Path(source).parent
    mat = f.string("material", default=None)
    mf = f.string("machine_functions", default=None)

    p = f.sub("pipe")
    D = p.number("diameter_m", lo=1e-3, hi=2.0, unit="m")
    rough = p.number("roughness_m", lo=0.0, hi=0.05 * D, default=1.5e-6, unit="m (at most 5 % of the diameter)")
    p.reject_unknown()

    g = f.sub("gas")
    has_v, has_m = g.has("superficial_velocity_mps"), g.has("mass_flow_kgps")
    if has_v == has_m:
        raise g.error("superficial_velocity_mps", g.table.get("superficial_velocity_mps"),
                      "give exactly one of superficial_velocity_mps or mass_flow_kgps")
    v = g.number("superficial_velocity_mps", lo=0.0, hi=340.0, lo_open=True, default=None, unit="m/s (subsonic)")
    mg = g.number("mass_flow_kgps", lo=0.0, hi=1e3, lo_open=True, default=None, unit="kg/s")
    P = g.number("pressure_Pa", lo=1e4, hi=1e7, unit="Pa (absolute)")
    at = g.choice("pressure_at", ("inlet", "outlet"), default="outlet")
    T = g.number("temperature_K", lo=200.0, hi=1000.0, default=293.15, unit="K")
    mu = g.number("viscosity_Pas", lo=1e-6, hi=1e-3, default=air_viscosity_Pas(T), unit="Pa s")
    Rs = g.number("gas_constant_JpkgK", lo=50.0, hi=5000.0, default=R_AIR_JPKGK, unit="J/(kg K)")
    g.reject_unknown()
    gas = Gas(P, at, T, mu, Rs, v, mg)

    so = f.sub("solids")
    ms = so.number("mass_flow_kgps", lo=0.0, hi=1e3, unit="kg/s")
    psd = _parse_psd(so.sub("psd"))
    fvr = so.number("feed_velocity_ratio", lo=0.0, hi=1.0, lo_open=True, default=0.1)
    so.reject_unknown()
    if psd.edges_m[-1] >= D / 2.0:
        raise InputError(source, "solids.psd.edges_m", psd.edges_m[-1],
                         f"particles must be smaller than half the pipe diameter ({D / 2:g} m)")

    o = f.sub("outlet", required=False)
    outlet = Outlet()
    if o is not None:
        outlet = Outlet(o.number("impact_velocity_ratio", lo=0.0, hi=1.5, default=0.0),
                        o.string("target", default="target"))
        o.reject_unknown()

    segs_raw = f.raw("segments", expected="a non-empty list of [[segments]] tables (kind = \"straight\" or \"bend\"; docs/formats.md section 1)")
    if not isinstance(segs_raw, list) or not segs_raw:
        raise f.error("segments", segs_raw, "must be a non-empty list of [[segments]] tables")
    segments = tuple(_parse_segment(Fields(s, source, f"segments[{k}]"), k, D) for k, s in enumerate(segs_raw))
    f.reject_unknown()
    layout = Layout(name, Pipe(D, rough), gas, Solids(ms, psd, fvr), segments, heading,
                    (base / mat).resolve() if mat else None, (base / mf).resolve() if mf else None, source,
                    outlet)
    layout.centreline()  # geometric checks
    return layout


def load_layout(path: str | Path) -> Layout:
    """Read and validate a layout TOML file (docs/formats.md section 1)."""
    path = Path(path)
    return parse_layout(read_toml(path), str(path), path.parent)


def layout_to_dict(layout: Layout) -> dict:
    """A plain dict of the validated layout, for metadata and provenance."""
    segs = []
    for s in layout.segments:
        if isinstance(s, Straight):
            segs.append({"kind": "straight", "length_m": s.length_m, "inclination_deg": s.inclination_deg})
        else:
            segs.append({"kind": "bend", "deflection_deg": s.deflection_deg, "radius_m": s.radius_m,
                         "plane": s.plane, "turn": s.turn})
    g = layout.gas
    return {
        "format_version": 1, "name": layout.name, "heading_deg": layout.heading_deg,
        "pipe": {"diameter_m": layout.pipe.diameter_m, "roughness_m": layout.pipe.roughness_m},
        "gas": {"superficial_velocity_mps": g.superficial_velocity_mps, "mass_flow_kgps": g.mass_flow_kgps,
                "pressure_Pa": g.pressure_Pa, "pressure_at": g.pressure_at, "temperature_K": g.temperature_K,
                "viscosity_Pas": g.viscosity_Pas, "gas_constant_JpkgK": g.gas_constant_JpkgK},
        "solids": {"mass_flow_kgps": layout.solids.mass_flow_kgps, "feed_velocity_ratio": layout.solids.feed_velocity_ratio,
                   "psd": {"edges_m": list(layout.solids.psd.edges_m),
                           "mass_fractions": list(layout.solids.psd.mass_fractions)}},
        "segments": segs,
        "outlet": {"impact_velocity_ratio": layout.outlet.impact_velocity_ratio, "target": layout.outlet.target},
    }
