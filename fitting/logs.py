"""Read and validate CFD-DEM collision logs (docs/formats.md section 6).

Only the columns the fit needs are read (``pq.read_table(columns=...)``); strings are turned
into small integer codes at once so that millions of rows stay cheap. Every problem with a
log raises :class:`predictor.validation.InputError` naming the file and the field.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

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


def _wall_roughness_deg(meta: dict) -> float:
    """The case's DEM wall roughness (``case.dem.extra.wall_roughness_deg``; absent: 0, smooth)."""
    v = _get(meta, "case", "dem", "extra", "wall_roughness_deg")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0.0


def _numeric(values) -> bool:
    """A numeric column (int or float; not bool, string or object)."""
    dt = np.asarray(values).dtype
    return np.issubdtype(dt, np.number) and not np.issubdtype(dt, np.bool_)


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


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


def _check_residence(res: dict, n_seg: int | None, file: str) -> None:
    """Passages: positive finite diameters, finite entry times, exits after entries (NaN: still inside)."""
    d = np.asarray(res["d_m"], dtype=float)
    if np.any(~np.isfinite(d) | (d <= 0)):
        i = _first_bad(~np.isfinite(d) | (d <= 0))
        raise InputError(file, f"d_m[{i}]", float(d[i]), "must be a finite diameter > 0 m")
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


def read_log(path: str | Path, classes_m: np.ndarray | None = None) -> CaseLog:
    """Read ``collisions.parquet`` and the ``residence.parquet`` beside it, validating metadata
    (format_version, complete, units, u_gas_mps, solids_fraction_mean) and columns."""
    path = Path(path)
    file = str(path)
    meta, schema = _read_meta(path)
    if not is_supported_version(meta.get("format_version"), LOG_FORMAT_VERSIONS):
        raise InputError(file, "metadata.format_version", meta.get("format_version"),
                         "supported versions: " + ", ".join(map(str, LOG_FORMAT_VERSIONS)))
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
    u_gas = _number(meta, "u_gas_mps", file, lo=0.0)
    if u_gas <= 0:
        raise InputError(file, "metadata.u_gas_mps", u_gas, "must be > 0 m/s")
    phi = _number(meta, "solids_fraction_mean", file, lo=0.0)
    if not 0.0 < phi < 1.0:
        raise InputError(file, "metadata.solids_fraction_mean", phi, "must be in (0, 1)")

    lay = _layout(meta)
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

    deflection = {}
    radii = {}
    pipe_d = None
    s_edges = None
    if isinstance(lay, dict):
        pipe_d = _get(lay, "pipe", "diameter_m")
        lengths = []
        for i, seg in enumerate(lay.get("segments") or []):
            if not isinstance(seg, dict):
                lengths.append(None)
                continue
            if seg.get("kind") == "bend":
                if seg.get("deflection_deg") is not None:
                    deflection[i] = float(seg["deflection_deg"])
                elif seg.get("elbow_angle_deg") is not None:
                    deflection[i] = 180.0 - float(seg["elbow_angle_deg"])
                radius = seg.get("radius_m")
                if radius is None and seg.get("radius_over_D") is not None and isinstance(pipe_d, (int, float)):
                    radius = seg["radius_over_D"] * pipe_d
                if isinstance(radius, (int, float)):
                    radii[i] = float(radius)
                lengths.append(radius * np.radians(deflection[i]) if radius is not None and i in deflection else None)
            else:
                lengths.append(seg.get("length_m"))
        if lengths and all(isinstance(v, (int, float)) for v in lengths):
            s_edges = np.concatenate([[0.0], np.cumsum(np.asarray(lengths, dtype=float))])

    name = _get(meta, "case", "name") or path.parent.name or path.stem
    material = _material(meta, path)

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
    for c in ("t_s", "d_i_m", "vn_mps"):
        if not np.all(np.isfinite(ev[c])):
            i = int(np.flatnonzero(~np.isfinite(ev[c]))[0])
            raise InputError(file, f"{c}[{i}]", float(ev[c][i]), "must be finite")
    if np.any(ev["vn_mps"] < 0):
        i = int(np.flatnonzero(ev["vn_mps"] < 0)[0])
        raise InputError(file, f"vn_mps[{i}]", float(ev["vn_mps"][i]), "must be >= 0 (approaching normal velocity)")
    if np.any(ev["d_i_m"] <= 0):
        i = int(np.flatnonzero(ev["d_i_m"] <= 0)[0])
        raise InputError(file, f"d_i_m[{i}]", float(ev["d_i_m"][i]), "must be > 0 m")
    n_seg = len(s_edges) - 1 if s_edges is not None else None
    _check_segment_index(ev["segment_index"], n_seg, file, "segment_index")
    bend_segs = np.unique(ev["segment_index"][ev["segment_kind"] == 1])
    for s in bend_segs:
        if int(s) not in deflection:
            raise InputError(file, "metadata.case.layout.segments", int(s),
                             "a bend segment of the log has no deflection_deg in the layout metadata")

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
    for c in optional:
        res[c] = np.asarray(rtab.column(c).to_numpy(zero_copy_only=False), dtype=float)
    del rtab

    notes = []
    t0 = _number(meta, "t_log_start_s", file, required=False)
    t1 = _number(meta, "t_log_end_s", file, required=False)
    if t0 is None:
        t0 = float(ev["t_s"].min()) if ev["t_s"].size else 0.0
        notes.append("metadata.t_log_start_s missing: first event time used")
    if t1 is None:
        t1 = float(ev["t_s"].max()) if ev["t_s"].size else t0
        notes.append("metadata.t_log_end_s missing: last event time used")
    if not t1 > t0:
        raise InputError(file, "metadata.t_log_end_s", t1, f"must be > t_log_start_s = {t0:g} s")
    synthetic = bool(_get(meta, "provenance", "synthetic"))
    return CaseLog(name=str(name), path=path, residence_path=rpath, u_gas_mps=u_gas, solids_fraction=phi,
                   t_start_s=t0, t_end_s=t1, edges_m=edges, deflection_by_segment=deflection,
                   segment_s_edges_m=s_edges, bend_radius_by_segment=radii,
                   pipe_diameter_m=float(pipe_d) if isinstance(pipe_d, (int, float)) else None,
                   material=material if isinstance(material, dict) else None, synthetic=synthetic,
                   ev=ev, res=res, notes=notes, wall_roughness_deg=_wall_roughness_deg(meta))
