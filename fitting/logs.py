"""Read and validate CFD-DEM collision logs (docs/formats.md section 6).

Only the columns the fit needs are read (``pq.read_table(columns=...)``); strings are turned
into small integer codes at once so that millions of rows stay cheap. Every problem with a
log raises :class:`predictor.validation.InputError` naming the file and the field.

Bounds (docs/formats.md section 6; one message per column naming the file, the column, how many
rows are outside, the first of them and the allowed range):

* metadata: ``u_gas_mps`` in [0.5, 100] m/s (``GAS_VELOCITY_RANGE_MPS``: below 0.5 m/s nothing is
  conveyed, pick-up velocities of mm particles are several m/s; above 100 m/s the gas is
  compressible, Mach 0.3, and no conveying line runs so fast); ``solids_fraction_mean`` in
  [1e-6, 0.6) (as the machine functions' ``reference_solids_fraction``: below 1e-6 hardly any
  particle-particle contact, 0.6 random close packing); ``t_log_end_s`` > ``t_log_start_s`` >= 0.
* events: every numeric column finite (``d_j_m`` NaN on wall rows only); ``vn_mps``, ``vt_mps``
  >= 0 and, like |``vx_mps``|, |``vy_mps``|, |``vz_mps``|, at most ``ROW_VELOCITY_CEILING`` =
  min(5 u_gas, 300 m/s). Particles fly slower than the gas (at most about 1.5 u_gas in the local
  jets of a bend), so even a head-on particle-particle impact stays below 3 u_gas, the ceiling
  of the machine functions' mean impact velocities; single rows get room up to 5 u_gas for the
  far tails of logs drawn from unbounded distributions (``fitting.synthetic``: 3.05 u_gas in
  one row of 17,622) and the DEM's onset corrections. ``d_i_m``, ``d_j_m`` in (0, D) with
  D the layout's pipe diameter; ``s_m`` in [0, line length] (within one diameter);
  ``t_s`` inside the log window [t_log_start_s, t_log_end_s] (within max(1e-4 s, 1e-3 of the
  window): contact onsets are moved back by less than a DEM step); ids >= 0 (``id_j`` -1 on walls).
* residence: ``d_m`` in (0, D); ``t_enter_s`` in [0, t_log_end_s], ``t_exit_s`` (NaN: still
  inside) in [t_enter_s, t_log_end_s] (same tolerance).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from predictor.validation import AsWritten
from predictor.machine_functions import SOLIDS_FRACTION_RANGE
from predictor.validation import InputError, is_supported_version

LOG_FORMAT_VERSIONS = (1,)
SEGMENT_KINDS = ("straight", "bend")
COLLISION_KINDS = ("wall", "particle")

# column -> unit required in metadata "units" (None: dimensionless, not checked)
EVENT_COLUMNS = {
    "t_s": "s", "kind": None, "id_i": None, "id_j": None, "d_i_m": "m", "d_j_m": "m",
    "segment_index": None, "segment_kind": None, "s_m": "m", "vn_mps": "m/s", "vt_mps": "m/s",
    "vx_mps": "m/s", "vy_mps": "m/s", "vz_mps": "m/s",
}
RESIDENCE_COLUMNS = ("id", "d_m", "segment_index", "segment_kind", "t_enter_s", "t_exit_s")
# particle speed at segment entry and exit (logs written since the residence table carries them):
# the bend velocity ratio is then measured on every passage, not only on colliding particles
RESIDENCE_OPTIONAL_COLUMNS = ("v_enter_mps", "v_exit_mps")
GAS_VELOCITY_RANGE_MPS = (0.5, 100.0)
ROW_VELOCITY_CEILING = (5.0, 300.0)   # (factor on u_gas, absolute m/s): module docstring
_UNIT_ALIASES = {"m/s": {"m/s", "mps", "m s-1", "m s^-1", "m*s^-1"}, "s": {"s"}, "m": {"m"}}


@dataclass
class CaseLog:
    """One CFD-DEM case: its events (numpy columns) and particle passages."""

    name: str
    path: Path
    residence_path: Path
    u_gas_mps: float
    solids_fraction: float
    t_start_s: float
    t_end_s: float
    edges_m: np.ndarray | None
    deflection_by_segment: dict[int, float]
    segment_s_edges_m: np.ndarray | None   # centreline arc length at each segment junction (from the layout)
    bend_radius_by_segment: dict[int, float]
    pipe_diameter_m: float | None
    material: dict | None
    synthetic: bool
    ev: dict[str, np.ndarray] = field(repr=False)   # event columns; kind/segment_kind as codes
    res: dict[str, np.ndarray] = field(repr=False)  # residence columns
    notes: list[str] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    wall_roughness_deg: float = 0.0  # virtual-wall roughness of the DEM run (case dem.extra), 0 = smooth
    wall_roughness_relative: float = 0.0  # its shape share: tilt s.d. per unit incidence angle (dem.extra)
    meta: dict = field(default_factory=dict, repr=False)  # the log's metadata (its case: fitting.envelope)


def _read_meta(path: Path) -> tuple[dict, pa.Schema]:
    try:
        schema = pq.read_schema(path)
    except FileNotFoundError:
        raise InputError(str(path), "<file>", str(path), "file does not exist") from None
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(str(path), "<file>", str(path), f"is not a readable Parquet file ({exc})") from None
    raw = (schema.metadata or {}).get(b"attrition")
    if raw is None:
        raise InputError(str(path), "metadata.attrition", None, "missing schema metadata key 'attrition' (formats.md section 6)")
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(str(path), "metadata.attrition", raw[:60], "must be JSON") from None
    if not isinstance(meta, dict):
        raise InputError(str(path), "metadata.attrition", type(meta).__name__, "must be a JSON object")
    return meta, schema


def _get(d: dict | None, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _number(meta: dict, key: str, file: str, lo: float | None = None, required: bool = True):
    v = meta.get(key)
    if v is None and not required:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (lo is not None and v < lo):
        raise InputError(file, f"metadata.{key}", v, "must be a finite number" + (f" >= {lo:g}" if lo is not None else ""))
    return float(v)


def _codes(col: pa.ChunkedArray, allowed: tuple[str, ...], file: str, name: str) -> np.ndarray:
    """String column -> int8 codes (index into ``allowed``); unknown values are an error."""
    col = col.cast(pa.string()) if not pa.types.is_dictionary(col.type) else col.cast(pa.string())
    out = np.full(len(col), -1, dtype=np.int8)
    for i, a in enumerate(allowed):
        out[np.asarray(pc.fill_null(pc.equal(col, a), False))] = i
    bad = np.flatnonzero(out < 0)
    if bad.size:
        raise InputError(file, name, col[int(bad[0])].as_py(), "must be one of " + ", ".join(map(repr, allowed)))
    return out


def _layout(meta: dict) -> dict | None:
    lay = _get(meta, "case", "layout")
    return lay if isinstance(lay, dict) else (meta.get("layout") if isinstance(meta.get("layout"), dict) else None)


def _material(meta: dict, path: Path) -> dict | None:
    """Contact properties for the censor threshold: metadata ``material`` table, else the
    case's material file (``case.material_path``); the DEM-softened moduli of ``dem_meta.json``
    beside the log (``summary.youngs_modulus_used_Pa``) override the material's."""
    mat = meta.get("material") if isinstance(meta.get("material"), dict) else _get(meta, "case", "material")
    mat = dict(mat) if isinstance(mat, dict) else None
    mpath = _get(meta, "case", "material_path")
    if mat is None and isinstance(mpath, str) and Path(mpath).is_file():
        try:
            from predictor.material import load_material

            m = load_material(mpath)
            mat = {"density_kgpm3": m.density_kgpm3, "youngs_modulus_Pa": m.youngs_modulus_Pa,
                   "poisson_ratio": m.poisson_ratio,
                   "wall": {"youngs_modulus_Pa": m.wall.youngs_modulus_Pa, "poisson_ratio": m.wall.poisson_ratio}}
        except InputError:
            mat = None
    dem_meta = path.with_name("dem_meta.json")
    if mat is not None and dem_meta.is_file():
        try:
            summ = json.loads(dem_meta.read_text()).get("summary", {})
        except (json.JSONDecodeError, UnicodeDecodeError, OSError):
            summ = {}
        if isinstance(summ.get("youngs_modulus_used_Pa"), (int, float)):
            mat["youngs_modulus_Pa"] = float(summ["youngs_modulus_used_Pa"])
        if isinstance(summ.get("wall_youngs_modulus_used_Pa"), (int, float)):
            mat["wall"] = {**(mat.get("wall") or {}), "youngs_modulus_Pa": float(summ["wall_youngs_modulus_used_Pa"])}
    return mat


def _wall_roughness_deg(meta: dict, key: str = "wall_roughness_deg") -> float:
    """The case's DEM wall roughness (``case.dem.extra.wall_roughness_deg``, or ``key``:
    ``wall_roughness_relative``; absent: 0, smooth)."""
    v = _get(meta, "case", "dem", "extra", key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0.0


def _numeric(values) -> bool:
    """A numeric column (int or float; not bool, string or object)."""
    dt = np.asarray(values).dtype
    return np.issubdtype(dt, np.number) and not np.issubdtype(dt, np.bool_)


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _refuse_rows(file: str, col: str, values, bad: np.ndarray, allowed: str) -> None:
    """One message for a column: how many rows break the bound, the first of them, the allowed range."""
    bad = np.asarray(bad, bool)
    if not np.any(bad):
        return
    i = _first_bad(bad)
    v = np.asarray(values)[i]
    v = float(v) if np.issubdtype(np.asarray(values).dtype, np.number) else v
    raise InputError(file, f"{col}[{i}]", v,
                     f"{int(bad.sum())} of {bad.size} rows outside the allowed range (row {i} shown): {allowed}")


def _tol_s(t0: float, t1: float) -> float:
    return max(1e-4, 1e-3 * (t1 - t0))


def _check_event_columns(ev: dict, file: str, u_gas: float, pipe_d, line_length_m, t0: float, t1: float) -> None:
    """Physical bounds of every event column (module docstring)."""
    vmax = min(ROW_VELOCITY_CEILING[0] * u_gas, ROW_VELOCITY_CEILING[1])
    vtext = (f"<= {vmax:.4g} m/s (min({ROW_VELOCITY_CEILING[0]:g} u_gas, {ROW_VELOCITY_CEILING[1]:g} m/s) with "
             f"metadata.u_gas_mps = {u_gas:g} m/s: particles fly slower than the gas)")
    with np.errstate(invalid="ignore"):
        for c in ("t_s", "d_i_m", "s_m", "vn_mps", "vt_mps", "vx_mps", "vy_mps", "vz_mps", "id_i", "id_j"):
            v = np.asarray(ev[c], float)
            _refuse_rows(file, c, v, ~np.isfinite(v), "must be finite")
        for c in ("vn_mps", "vt_mps"):
            v = np.asarray(ev[c], float)
            what = "approaching normal velocity" if c == "vn_mps" else "tangential speed"
            _refuse_rows(file, c, v, v < 0, f"must be >= 0 ({what})")
            _refuse_rows(file, c, v, v > vmax, f"must be {vtext}")
        for c in ("vx_mps", "vy_mps", "vz_mps"):
            v = np.asarray(ev[c], float)
            _refuse_rows(file, c, v, np.abs(v) > vmax, f"|{c}| must be {vtext}")
        dmax = float(pipe_d) if isinstance(pipe_d, (int, float)) and pipe_d > 0 else 1.0
        dtext = (f"in (0, {dmax:g}) m (smaller than the pipe diameter, metadata.case.layout.pipe.diameter_m)"
                 if dmax != 1.0 else "in (0, 1) m")
        d = np.asarray(ev["d_i_m"], float)
        _refuse_rows(file, "d_i_m", d, (d <= 0) | (d >= dmax), f"must be {dtext}")
        dj = np.asarray(ev["d_j_m"], float)
        pp = ev["kind"] == 1
        _refuse_rows(file, "d_j_m", dj, pp & ~np.isfinite(dj), "must be finite on particle-particle rows (NaN on walls only)")
        _refuse_rows(file, "d_j_m", dj, pp & ((dj <= 0) | (dj >= dmax)), f"must be {dtext}")
        _refuse_rows(file, "id_i", ev["id_i"], np.asarray(ev["id_i"]) < 0, "must be a particle id >= 0")
        _refuse_rows(file, "id_j", ev["id_j"], np.asarray(ev["id_j"]) < -1, "must be a partner id >= 0, or -1 for a wall")
        s = np.asarray(ev["s_m"], float)
        if line_length_m is not None:
            tol = dmax if dmax != 1.0 else 0.0
            _refuse_rows(file, "s_m", s, (s < -tol) | (s > line_length_m + tol),
                         f"must be in [0, {line_length_m:g}] m (the centreline of the layout, within one pipe diameter)")
        else:
            _refuse_rows(file, "s_m", s, s < 0, "must be >= 0 m (centreline arc length)")
        t = np.asarray(ev["t_s"], float)
        tol = _tol_s(t0, t1)
        _refuse_rows(file, "t_s", t, (t < t0 - tol) | (t > t1 + tol),
                     f"must lie inside the log window [t_log_start_s, t_log_end_s] = [{t0:g}, {t1:g}] s")


def _check_segment_index(seg: np.ndarray, n_seg: int | None, file: str, col: str) -> None:
    """Segment indices must be whole numbers of the layout's segments (0 .. n_seg - 1)."""
    seg = np.asarray(seg)
    bad = seg < 0
    if n_seg is not None:
        bad |= seg >= n_seg
    if np.issubdtype(seg.dtype, np.floating):
        bad |= ~np.isfinite(seg) | (seg != np.round(seg))
    if np.any(bad):
        i = _first_bad(bad)
        allowed = f"a segment of the layout, 0 to {n_seg - 1}" if n_seg is not None else "an integer >= 0"
        raise InputError(file, f"{col}[{i}]", float(seg[i]), f"must be {allowed}")


def _check_residence_window(res: dict, file: str, pipe_d, t1: float, tol: float) -> None:
    """Passages inside the log: diameters below the pipe's, entries in [0, t_log_end_s], exits before its end."""
    dmax = float(pipe_d) if isinstance(pipe_d, (int, float)) and pipe_d > 0 else None
    if dmax is not None:
        d = np.asarray(res["d_m"], float)
        _refuse_rows(file, "d_m", d, d >= dmax,
                     f"must be in (0, {dmax:g}) m (smaller than the pipe diameter of the log's layout)")
    t_in = np.asarray(res["t_enter_s"], float)
    _refuse_rows(file, "t_enter_s", t_in, (t_in < 0) | (t_in > t1 + tol),
                 f"must be in [0, t_log_end_s = {t1:g}] s (a passage that starts after the log ends is not in it)")
    t_out = np.asarray(res["t_exit_s"], float)
    with np.errstate(invalid="ignore"):
        _refuse_rows(file, "t_exit_s", t_out, np.isfinite(t_out) & (t_out > t1 + tol),
                     f"must be <= t_log_end_s = {t1:g} s (NaN: the particle had not left the segment)")


def _check_residence(res: dict, n_seg: int | None, file: str) -> None:
    """Passages: positive finite diameters, finite entry times, exits after entries (NaN: still inside)."""
    d = np.asarray(res["d_m"], dtype=float)
    if np.any(~np.isfinite(d) | (d <= 0)):
        bad = ~np.isfinite(d) | (d <= 0)
        i = _first_bad(bad)
        raise InputError(file, f"d_m[{i}]", float(d[i]),
                         f"{int(bad.sum())} of {bad.size} rows outside the allowed range (row {i} shown): "
                         "must be a finite diameter > 0 m")
    t_in = np.asarray(res["t_enter_s"], dtype=float)
    if np.any(~np.isfinite(t_in)):
        i = _first_bad(~np.isfinite(t_in))
        raise InputError(file, f"t_enter_s[{i}]", float(t_in[i]), "must be finite (s)")
    t_out = res["t_exit_s"]
    bad = np.isinf(t_out) | (np.isfinite(t_out) & (t_out < t_in))
    if np.any(bad):
        i = _first_bad(bad)
        raise InputError(file, f"t_exit_s[{i}]", float(t_out[i]),
                         f"must be >= t_enter_s = {t_in[i]:g} s (or NaN: the particle had not left the segment)")
    _check_segment_index(res["segment_index"], n_seg, file, "segment_index")


def _check_format(meta: dict, schema: pa.Schema, file: str) -> None:
    """The log's format version, completeness, required columns and their units (formats.md section 6)."""
    if not is_supported_version(meta.get("format_version"), LOG_FORMAT_VERSIONS):
        v = meta.get("format_version")
        raise InputError(file, "metadata.format_version", AsWritten(v) if isinstance(v, float) else v,
                         ("must be an integer; " if isinstance(v, float) else "")
                         + "supported versions: " + ", ".join(map(str, LOG_FORMAT_VERSIONS)))
    if meta.get("complete") is not True:
        raise InputError(file, "metadata.complete", meta.get("complete"),
                         "the log is marked incomplete (the run did not finish); refit from a complete run")
    units = meta.get("units")
    if not isinstance(units, dict):
        raise InputError(file, "metadata.units", units, "must be a table {column: unit}")
    missing = [c for c in EVENT_COLUMNS if c not in schema.names]
    if missing:
        raise InputError(file, "columns", ", ".join(missing), "missing required column(s) (formats.md section 6)")
    for col, unit in EVENT_COLUMNS.items():
        if unit is None:
            continue
        got = units.get(col)
        if got is None:
            raise InputError(file, f"metadata.units.{col}", None, f"missing unit; must be {unit!r}")
        if str(got).strip() not in _UNIT_ALIASES[unit]:
            raise InputError(file, f"metadata.units.{col}", got, f"wrong unit; must be {unit!r}")


def _flow_conditions(meta: dict, file: str) -> tuple[float, float]:
    """The case's gas velocity (m/s) and mean solids volume fraction, inside their physical ranges."""
    u_gas = _number(meta, "u_gas_mps", file, lo=0.0)
    if not GAS_VELOCITY_RANGE_MPS[0] <= u_gas <= GAS_VELOCITY_RANGE_MPS[1]:
        raise InputError(file, "metadata.u_gas_mps", u_gas,
                         f"must be in [{GAS_VELOCITY_RANGE_MPS[0]:g}, {GAS_VELOCITY_RANGE_MPS[1]:g}] m/s (pneumatic "
                         "conveying: below it nothing is conveyed, above it the gas is compressible)")
    phi = _number(meta, "solids_fraction_mean", file, lo=0.0)
    if not SOLIDS_FRACTION_RANGE[0] <= phi < SOLIDS_FRACTION_RANGE[1]:
        raise InputError(file, "metadata.solids_fraction_mean", phi,
                         f"must be in [{SOLIDS_FRACTION_RANGE[0]:g}, {SOLIDS_FRACTION_RANGE[1]:g}) (solids volume "
                         "fraction: below it hardly any particle-particle contact to fit, 0.6 is random close packing)")
    return u_gas, phi


def _size_class_edges(lay: dict | None, classes_m, file: str) -> np.ndarray:
    """Size-class edges in m: the given ``classes_m``, else the layout's PSD edges; >= 2, increasing, positive."""
    edges = None
    if classes_m is not None:
        edges = np.asarray(classes_m, dtype=float)
    else:
        e = _get(lay, "solids", "psd", "edges_m")
        if e is None:
            raise InputError(file, "metadata.case.layout.solids.psd.edges_m", None,
                             "no size-class edges in the log: pass --classes EDGES_m (comma-separated, m)")
        edges = np.asarray(e, dtype=float)
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.isfinite(edges)) or np.any(edges <= 0) \
            or np.any(np.diff(edges) <= 0):
        raise InputError(file, "size-class edges", edges.tolist(), "must be >= 2 increasing positive diameters in m")
    return edges


def _segment_number(seg: dict, i: int, key: str, lo: float, hi: float, file: str) -> float | None:
    """A layout segment's number ``key`` in (lo, hi] (None if absent)."""
    v = seg.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not lo < v <= hi:
        raise InputError(file, f"metadata.case.layout.segments[{i}].{key}", v,
                         f"must be a number in ({lo:g}, {hi:g}] (docs/formats.md section 1)")
    return float(v)


def _bend_geometry(seg: dict, i: int, pipe_d, file: str) -> tuple[float | None, float | None]:
    """A bend segment's deflection (deg; from deflection_deg, else 180 - elbow_angle_deg) and radius (m)."""
    defl = _segment_number(seg, i, "deflection_deg", 0.0, 180.0, file)
    elbow = _segment_number(seg, i, "elbow_angle_deg", -1e-300, 180.0, file) if defl is None else None
    if defl is None and elbow is not None:
        defl = 180.0 - elbow
    radius = _segment_number(seg, i, "radius_m", 0.0, 1e4, file)
    rd = _segment_number(seg, i, "radius_over_D", 0.0, 1e4, file)
    if radius is None and rd is not None and pipe_d is not None:
        radius = rd * float(pipe_d)
    return defl, radius


def _layout_geometry(lay: dict | None, file: str) -> tuple:
    """Pipe diameter (m), bend deflections (deg) and radii (m) by segment, arc length (m) at each junction."""
    deflection = {}
    radii = {}
    pipe_d = None
    s_edges = None
    if not isinstance(lay, dict):
        return pipe_d, deflection, radii, s_edges
    pipe_d = _get(lay, "pipe", "diameter_m")
    if pipe_d is not None and (isinstance(pipe_d, bool) or not isinstance(pipe_d, (int, float))
                               or not np.isfinite(pipe_d) or not 0.0 < pipe_d <= 2.0):
        raise InputError(file, "metadata.case.layout.pipe.diameter_m", pipe_d, "must be a pipe diameter in (0, 2] m")
    lengths = []
    segs = lay.get("segments") or []
    if not isinstance(segs, list):
        raise InputError(file, "metadata.case.layout.segments", segs, "must be a list of segment tables")
    for i, seg in enumerate(segs):
        if not isinstance(seg, dict):
            lengths.append(None)
            continue
        if seg.get("kind") == "bend":
            defl, radius = _bend_geometry(seg, i, pipe_d, file)
            if defl is not None:
                deflection[i] = defl
            if radius is not None:
                radii[i] = radius
            lengths.append(radius * np.radians(deflection[i]) if radius is not None and i in deflection else None)
        else:
            lengths.append(_segment_number(seg, i, "length_m", 0.0, 1e5, file))
    if lengths and all(isinstance(v, (int, float)) for v in lengths):
        s_edges = np.concatenate([[0.0], np.cumsum(np.asarray(lengths, dtype=float))])
    return pipe_d, deflection, radii, s_edges


def _read_events(path: Path, file: str) -> dict[str, np.ndarray]:
    """The event columns as numpy arrays (kind and segment_kind as codes), one column at a time."""
    ev = {}
    try:
        pf = pq.ParquetFile(path)
        for c in EVENT_COLUMNS:   # one column at a time: peak memory ~ numpy columns + one Arrow column
            col = pf.read(columns=[c]).column(c)
            if c == "kind":
                ev[c] = _codes(col, COLLISION_KINDS, file, "kind")
            elif c == "segment_kind":
                ev[c] = _codes(col, SEGMENT_KINDS, file, "segment_kind")
            else:
                ev[c] = np.array(col.to_numpy(zero_copy_only=False))
                if not _numeric(ev[c]):
                    raise InputError(file, c, str(col.type), "must be a numeric column (float64 or int64)")
            del col
            pa.default_memory_pool().release_unused()
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(file, "<file>", file, f"cannot read columns ({exc})") from None
    return ev


def _log_window(meta: dict, ev: dict, file: str) -> tuple[float, float, list[str]]:
    """The logging window [t_log_start_s, t_log_end_s] (s; missing ends: first / last event time) and notes."""
    t0 = _number(meta, "t_log_start_s", file, required=False)
    t1 = _number(meta, "t_log_end_s", file, required=False)
    notes = []
    t_ok = np.isfinite(np.asarray(ev["t_s"], float))
    if t0 is None:
        t0 = float(ev["t_s"][t_ok].min()) if t_ok.any() else 0.0
        notes.append("metadata.t_log_start_s missing: first event time used")
    if t1 is None:
        t1 = float(ev["t_s"][t_ok].max()) if t_ok.any() else t0
        notes.append("metadata.t_log_end_s missing: last event time used")
    if t0 < 0:
        raise InputError(file, "metadata.t_log_start_s", t0, "must be >= 0 s (simulated time)")
    if not t1 > t0:
        raise InputError(file, "metadata.t_log_end_s", t1, f"must be > t_log_start_s = {t0:g} s")
    return t0, t1, notes


def _check_events(ev: dict, file: str, u_gas: float, pipe_d, s_edges, deflection: dict,
                  t0: float, t1: float) -> int | None:
    """Bounds of the event columns, segment indices and bend deflections; returns the layout's segment count."""
    line_length = float(s_edges[-1]) if s_edges is not None and np.isfinite(s_edges[-1]) else None
    _check_event_columns(ev, file, u_gas, pipe_d, line_length, t0, t1)
    n_seg = len(s_edges) - 1 if s_edges is not None else None
    _check_segment_index(ev["segment_index"], n_seg, file, "segment_index")
    bend_segs = np.unique(ev["segment_index"][ev["segment_kind"] == 1])
    for s in bend_segs:
        if int(s) not in deflection:
            raise InputError(file, "metadata.case.layout.segments", int(s),
                             "a bend segment of the log has no deflection_deg in the layout metadata")
    return n_seg


def _read_residence(path: Path, n_seg: int | None, pipe_d, t0: float, t1: float) -> tuple[Path, dict]:
    """The ``residence.parquet`` beside the log: its path and validated passage columns."""
    rpath = path.with_name("residence.parquet")
    if not rpath.exists():
        raise InputError(str(rpath), "<file>", str(rpath), "residence.parquet must sit beside the collision log")
    try:
        rschema = pq.read_schema(rpath)
        rmiss = [c for c in RESIDENCE_COLUMNS if c not in rschema.names]
        if rmiss:
            raise InputError(str(rpath), "columns", ", ".join(rmiss), "missing required column(s) (formats.md section 6)")
        optional = [c for c in RESIDENCE_OPTIONAL_COLUMNS if c in rschema.names]
        rtab = pq.read_table(rpath, columns=list(RESIDENCE_COLUMNS) + optional)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(str(rpath), "<file>", str(rpath), f"is not a readable Parquet file ({exc})") from None
    res = {c: rtab.column(c).to_numpy(zero_copy_only=False) for c in RESIDENCE_COLUMNS if c != "segment_kind"}
    for c, v in res.items():
        if not _numeric(v):
            raise InputError(str(rpath), c, str(rtab.column(c).type), "must be a numeric column (float64 or int64)")
    res["segment_kind"] = _codes(rtab.column("segment_kind"), SEGMENT_KINDS, str(rpath), "segment_kind")
    res["t_exit_s"] = np.asarray(res["t_exit_s"], dtype=float)
    _check_residence(res, n_seg, str(rpath))
    _check_residence_window(res, str(rpath), pipe_d, t1, _tol_s(t0, t1))
    for c in optional:
        res[c] = np.asarray(rtab.column(c).to_numpy(zero_copy_only=False), dtype=float)
    del rtab
    return rpath, res


def read_log(path: str | Path, classes_m: np.ndarray | None = None) -> CaseLog:
    """Read ``collisions.parquet`` and the ``residence.parquet`` beside it, validating metadata
    (format_version, complete, units, u_gas_mps, solids_fraction_mean) and columns."""
    path = Path(path)
    file = str(path)
    meta, schema = _read_meta(path)
    _check_format(meta, schema, file)
    u_gas, phi = _flow_conditions(meta, file)
    lay = _layout(meta)
    edges = _size_class_edges(lay, classes_m, file)
    pipe_d, deflection, radii, s_edges = _layout_geometry(lay, file)
    name = _get(meta, "case", "name") or path.parent.name or path.stem
    material = _material(meta, path)
    ev = _read_events(path, file)
    t0, t1, notes = _log_window(meta, ev, file)
    n_seg = _check_events(ev, file, u_gas, pipe_d, s_edges, deflection, t0, t1)
    rpath, res = _read_residence(path, n_seg, pipe_d, t0, t1)
    synthetic = bool(_get(meta, "provenance", "synthetic"))
    return CaseLog(name=str(name), path=path, residence_path=rpath, u_gas_mps=u_gas, solids_fraction=phi,
                   t_start_s=t0, t_end_s=t1, edges_m=edges, deflection_by_segment=deflection,
                   segment_s_edges_m=s_edges, bend_radius_by_segment=radii,
                   pipe_diameter_m=float(pipe_d) if isinstance(pipe_d, (int, float)) else None,
                   material=material if isinstance(material, dict) else None, synthetic=synthetic,
                   ev=ev, res=res, notes=notes, wall_roughness_deg=_wall_roughness_deg(meta),
                   wall_roughness_relative=_wall_roughness_deg(meta, "wall_roughness_relative"), meta=meta)
