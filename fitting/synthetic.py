"""Synthetic collision logs drawn from known machine functions (for tests and benchmarks).

A line straight (L) - bend (R, deflection) - straight (L) is crossed by particles moving at
a constant speed v = slip * u_gas (times the bend velocity ratio after the bend). Collisions
of every passage are a Poisson process with the true rate (wall: per particle; particle-
particle: each particle initiates contacts at half the rate with a random partner of its
class present in the same segment, so each particle takes part at the true rate times the
segment's solids fraction over the line mean: binary collisions, as the fit assumes).
Normal impact velocities are drawn from the true family; slow "resting" wall contacts below
the censor threshold are added in straights and must be ignored by the fit.

Truth parameters are power laws (coef, exp_u, exp_d, exp_theta) as in docs/formats.md sec. 3.
An optional ``truth["post_bend"]`` ({"impacts_per_passage", "decay_length_m"} laws; the decay
length is taken at the smallest class) adds post-bend wall impacts to the second straight:
Poisson(N_inf (1 - exp(-L/lambda))) per passage at distances from a truncated exponential,
with normal velocities from the straight's wall law, or from ``truth["post_bend"]["impact_velocity"]``
({"family", "params"}, like the other laws) when given.
An optional ``truth["post_bend_particle"]`` (laws like ``truth["straight"]["particle"]``, the
deflection term taken at the case's deflection) replaces the particle-particle laws there.
``layout_kind = "straight"`` writes an entry straight and a straight without a bend instead, and
``feed_rate_factor`` scales the rates of the first straight (a feed that is not yet developed).
The files carry ``provenance.synthetic = true``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from fitting.censoring import group_threshold_mps
from predictor.provenance import provenance

Law = tuple[float, float, float, float]   # coef, exp_u, exp_d, exp_theta

SYNTHETIC_MATERIAL = {"density_kgpm3": 2500.0, "youngs_modulus_Pa": 5.0e7, "poisson_ratio": 0.25,
                      "wall": {"youngs_modulus_Pa": 2.0e11, "poisson_ratio": 0.3}}


def law(p: Law, u: float, d_m, theta_deg: float = 90.0):
    return p[0] * u ** p[1] * (np.asarray(d_m) / 1e-3) ** p[2] * (theta_deg / 90.0) ** p[3]


def default_truth() -> dict:
    """{segment_kind: {collision_kind: {"family", "params": {name: Law}, "rate_per_s": Law}},
    "velocity_ratio": Law}"""
    return {
        "straight": {
            "wall": {"family": "lognormal", "params": {"median_mps": (0.12, 1.0, 0.2, 0.0), "sigma_ln": (0.6, 0.0, 0.0, 0.0)},
                     "rate_per_s": (0.8, 1.0, -0.3, 0.0)},
            "particle": {"family": "lognormal", "params": {"median_mps": (0.05, 1.0, 0.0, 0.0), "sigma_ln": (0.8, 0.0, 0.0, 0.0)},
                         "rate_per_s": (0.5, 1.0, 0.0, 0.0)},
        },
        "bend": {
            "wall": {"family": "lognormal", "params": {"median_mps": (0.45, 1.0, 0.1, 0.5), "sigma_ln": (0.4, 0.0, 0.0, 0.0)},
                     "rate_per_s": (3.0, 1.0, 0.0, 1.0)},
            "particle": {"family": "lognormal", "params": {"median_mps": (0.08, 1.0, 0.0, 0.0), "sigma_ln": (0.7, 0.0, 0.0, 0.0)},
                         "rate_per_s": (1.0, 1.0, 0.0, 0.0)},
        },
        "velocity_ratio": (0.7, 0.0, 0.0, -0.3),
    }


@dataclass
class SyntheticCase:
    name: str
    u_gas_mps: float
    deflection_deg: float = 90.0
    edges_m: tuple = (0.8e-3, 1.2e-3, 1.8e-3, 2.7e-3)
    particles_per_class: int = 2000
    slip: float = 0.7
    straight_length_m: float = 2.0
    bend_radius_m: float = 0.15
    pipe_diameter_m: float = 0.05
    solids_fraction: float = 0.004
    feed_time_s: float = 2.0
    log_start_s: float = 0.2
    slow_contact_fraction: float = 0.3
    symmetric_pp_rows: bool = False     # also write the mirrored row of every pp contact
    complete: bool = True
    truth: dict = field(default_factory=default_truth)
    # "bend": straight - bend - straight; "straight": an entry straight of entry_length_m, then a
    # straight of straight_length_m (no bend)
    layout_kind: str = "bend"
    entry_length_m: float = 1.0
    feed_rate_factor: float = 1.0       # wall and pp rates of the first straight (the feed) x this


def _draw(rng, family: str, params: dict, n: int) -> np.ndarray:
    if family == "lognormal":
        return params["median_mps"] * np.exp(params["sigma_ln"] * rng.standard_normal(n))
    if family == "weibull":
        return params["scale_mps"] * rng.weibull(params["shape"], n)
    if family == "gamma":
        return rng.gamma(params["shape"], params["scale_mps"], n)
    raise ValueError(family)


_ROW_COLUMNS = ("t_s", "kind", "id_i", "id_j", "d_i_m", "d_j_m", "segment_index", "segment_kind",
                "s_m", "vn_mps", "vt_mps", "vx_mps", "vy_mps", "vz_mps")


@dataclass
class _Passages:
    """The particles of a synthetic case (``particles_per_class`` per size class, rounded down
    to even) and their passages through the segments at constant speeds."""

    d_cls: np.ndarray              # class diameters (geometric mean of the class edges)
    cls: np.ndarray                # class of every particle
    seg_len: list[float]
    kinds: list[str]               # "straight" / "bend" per segment
    s_start: list[float]           # arc length at each segment start
    speeds: list[np.ndarray]       # speed of every particle in each segment
    t_enter: list[np.ndarray]
    t_exit: list[np.ndarray]
    bend: bool

    @property
    def n_cls(self) -> int:
        return self.d_cls.size

    @property
    def n(self) -> int:
        return self.cls.size

    @property
    def pid(self) -> np.ndarray:
        return np.arange(self.n, dtype=np.int64)

    @property
    def d(self) -> np.ndarray:
        return self.d_cls[self.cls]


def write_case(out_dir: str | Path, case: SyntheticCase, seed: int = 1) -> Path:
    """Write ``out_dir/collisions.parquet`` and ``residence.parquet``; returns the log path."""
    rng = np.random.default_rng(seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pas = _passages(case, rng)
    t_end = case.feed_time_s
    rows = {c: [] for c in _ROW_COLUMNS}
    _draw_contacts(case, pas, rng, rows)
    cols = _log_columns(case, rows, t_end)
    log = out / "collisions.parquet"
    _write_collisions(log, cols, _log_meta(case, pas, t_end, seed))
    _write_residence(out / "residence.parquet", pas, t_end)
    return log


def _passages(case: SyntheticCase, rng) -> _Passages:
    """Particles fed uniformly over ``feed_time_s`` at v = slip u_gas, slowed by the bend velocity
    ratio after the bend (``layout_kind = "bend"``); segment entry and exit times."""
    edges = np.asarray(case.edges_m, float)
    d_cls = np.sqrt(edges[:-1] * edges[1:])
    n_cls = d_cls.size
    npc = case.particles_per_class - case.particles_per_class % 2
    n = npc * n_cls
    cls = np.repeat(np.arange(n_cls), npc)
    t0 = rng.uniform(0.0, case.feed_time_s, n)
    v = case.slip * case.u_gas_mps
    eta = law(case.truth["velocity_ratio"], case.u_gas_mps, d_cls, case.deflection_deg)[cls]
    arc = case.bend_radius_m * math.radians(case.deflection_deg)
    L = case.straight_length_m
    bend = case.layout_kind == "bend"
    if bend:
        seg_len = [L, arc, L]
        speeds = [np.full(n, v), np.full(n, v), v * eta]
    else:
        seg_len = [case.entry_length_m, L]
        speeds = [np.full(n, v), np.full(n, v)]
    n_seg = len(seg_len)
    s_start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]]).tolist()
    kinds = ["bend" if (bend and k == 1) else "straight" for k in range(n_seg)]
    t_enter, t_exit = [], []
    t = t0.copy()
    for k in range(n_seg):
        t_enter.append(t.copy())
        t = t + seg_len[k] / speeds[k]
        t_exit.append(t.copy())
    return _Passages(d_cls, cls, seg_len, kinds, s_start, speeds, t_enter, t_exit, bend)


def _draw_contacts(case: SyntheticCase, pas: _Passages, rng, rows: dict) -> None:
    """Wall and particle-particle contacts of every segment from the truth laws (``post_bend``
    wall impacts and ``post_bend_particle`` laws after the bend), and slow resting wall contacts
    below the censor threshold in the straights; appended to ``rows``."""
    cls, d_cls = pas.cls, pas.d_cls
    L = case.straight_length_m
    phi_rel = _solids_fraction_profile(pas)
    thr_wall = min(group_threshold_mps(SYNTHETIC_MATERIAL, "wall", float(dd))[0] for dd in d_cls)
    for seg in range(len(pas.seg_len)):
        sk = pas.kinds[seg]
        after_bend = pas.bend and seg == 2
        for ck in ("wall", "particle"):
            tr = case.truth[sk][ck]
            if after_bend and ck == "particle" and "post_bend_particle" in case.truth:
                tr = case.truth["post_bend_particle"]   # pp laws of the straight after the bend
            lam = law(tr["rate_per_s"], case.u_gas_mps, d_cls, case.deflection_deg)[cls]
            if seg == 0:
                lam = lam * case.feed_rate_factor
            if ck == "particle":   # binary collisions: rate proportional to the local solids fraction
                lam = lam * phi_rel[seg]
            vn_fn = _vn_sampler(rng, tr, case, cls, d_cls)
            _emit(case, pas, rng, rows, seg, ck, lam, vn_fn)
            if after_bend and ck == "wall" and "post_bend" in case.truth:
                # post-bend: N_inf exp(-x/lam_pb)/lam_pb per passage at distance x from the bend exit
                pb = case.truth["post_bend"]
                n_inf = law(pb["impacts_per_passage"], case.u_gas_mps, d_cls, case.deflection_deg)[cls]
                lam_pb = float(law(pb["decay_length_m"], case.u_gas_mps, d_cls[:1], case.deflection_deg)[0])
                if "impact_velocity" in pb:   # the excess impacts' own velocity law
                    vn_fn = _vn_sampler(rng, pb["impact_velocity"], case, cls, d_cls)
                _emit(case, pas, rng, rows, seg, ck, None, vn_fn, mean_count=n_inf * -np.expm1(-L / lam_pb),
                      x_fn=lambda n, lp=lam_pb: -lp * np.log1p(rng.uniform(0.0, 1.0, n) * np.expm1(-L / lp)))
        if sk == "straight" and case.slow_contact_fraction > 0:
            lam = case.slow_contact_fraction * law(case.truth[sk]["wall"]["rate_per_s"], case.u_gas_mps, d_cls)[cls]
            _emit(case, pas, rng, rows, seg, "wall", lam, lambda p: rng.uniform(0.0, 0.5 * thr_wall, p.size))


def _solids_fraction_profile(pas: _Passages) -> list[float]:
    """Solids fraction of every segment over the line mean: particle volume per metre, sum of
    d^3 / speed over the particles (all fed at the same rate)."""
    d3 = pas.d ** 3
    per_m = [float(np.sum(d3 / sp)) for sp in pas.speeds]
    line = float(np.dot(per_m, pas.seg_len) / np.sum(pas.seg_len))
    return [x / line for x in per_m]


def _vn_sampler(rng, tr: dict, case: SyntheticCase, cls: np.ndarray, d_cls: np.ndarray):
    """Normal velocities of the contacts of particles p from the truth law ``tr`` ({"family",
    "params"}) at the case's gas velocity and deflection, per size class."""
    pars = {k: law(p_, case.u_gas_mps, d_cls, case.deflection_deg) for k, p_ in tr["params"].items()}

    def vn_fn(p):
        out = np.empty(p.size)
        for c in range(d_cls.size):
            m = cls[p] == c
            out[m] = _draw(rng, tr["family"], {k: float(v_[c]) for k, v_ in pars.items()}, int(m.sum()))
        return out
    return vn_fn


def _emit(case: SyntheticCase, pas: _Passages, rng, rows: dict, seg: int, kind: str, lam, vn_fn,
          mean_count=None, x_fn=None) -> None:
    """Contacts of segment ``seg``: Poisson(lam T) per passage at uniform times, or
    Poisson(mean_count) per passage at distances x_fn(n) from the segment start."""
    t_enter, speeds, d = pas.t_enter[seg], pas.speeds[seg], pas.d
    T = pas.t_exit[seg] - t_enter
    # particle-particle: every particle initiates contacts at lam/2 with a random partner of its
    # class present in the same segment, so that each particle takes part at rate lam
    cnt = rng.poisson(mean_count if mean_count is not None else (0.5 if kind == "particle" else 1.0) * lam * T)
    p = np.repeat(pas.pid, cnt)
    if x_fn is None:
        te = t_enter[p] + rng.uniform(0.0, 1.0, p.size) * T[p]
    else:
        te = t_enter[p] + x_fn(p.size) / speeds[p]
    partner = np.full(p.size, -1, np.int64)
    if kind == "particle":
        ok = _pick_partners(pas, rng, t_enter, T, p, te, partner)
        p, te, partner = p[ok], te[ok], partner[ok]
    vn = vn_fn(p)
    sp = speeds[p] * (1.0 + 0.05 * rng.standard_normal(p.size))
    ang = 0.0 if not pas.bend else math.radians(case.deflection_deg) * (0.0 if seg == 0 else (1.0 if seg == 2 else 0.5))
    rows["t_s"].append(te)
    rows["kind"].append(np.full(p.size, kind, dtype=object))
    rows["id_i"].append(p)
    rows["id_j"].append(partner)
    rows["d_i_m"].append(d[p])
    rows["d_j_m"].append(d[partner] if kind == "particle" else np.full(p.size, np.nan))
    rows["segment_index"].append(np.full(p.size, seg, np.int32))
    rows["segment_kind"].append(np.full(p.size, pas.kinds[seg], dtype=object))
    rows["s_m"].append(pas.s_start[seg] + (te - t_enter[p]) * speeds[p])
    rows["vn_mps"].append(vn)
    rows["vt_mps"].append(vn * 0.5 * np.exp(0.3 * rng.standard_normal(p.size)))
    rows["vx_mps"].append(sp * math.cos(ang))
    rows["vy_mps"].append(sp * math.sin(ang))
    rows["vz_mps"].append(np.zeros(p.size))


def _pick_partners(pas: _Passages, rng, t_enter: np.ndarray, T: np.ndarray, p: np.ndarray, te: np.ndarray,
                   partner: np.ndarray) -> np.ndarray:
    """Partner of each particle-particle contact (particle ``p`` at time ``te``): a random other
    particle of its class in the segment at that time, written to ``partner``; returns the mask
    of the contacts that found one."""
    cls = pas.cls
    ok = np.zeros(p.size, bool)
    for c in range(pas.n_cls):
        members = np.flatnonzero(cls == c)
        order = members[np.argsort(t_enter[members], kind="stable")]
        te_sorted = t_enter[order]
        Tc = T[members[0]]            # equal speeds within a class: equal passage times
        m = np.flatnonzero(cls[p] == c)
        lo = np.searchsorted(te_sorted, te[m] - Tc, side="left")
        hi = np.searchsorted(te_sorted, te[m], side="right")
        self_pos = np.searchsorted(te_sorted, t_enter[p[m]], side="left")
        avail = hi - lo - 1
        pick = lo + np.floor(rng.uniform(0.0, 1.0, m.size) * np.maximum(avail, 0)).astype(np.int64)
        pick = np.where(pick >= self_pos, pick + 1, pick)
        good = avail > 0
        partner[m[good]] = order[np.minimum(pick[good], order.size - 1)]
        ok[m[good]] = True
    return ok


def _log_columns(case: SyntheticCase, rows: dict, t_end: float) -> dict:
    """Contacts within [log_start_s, t_end] in time order (with the mirrored pp rows if
    ``symmetric_pp_rows``), junction flags."""
    cols = {c: np.concatenate(v_) for c, v_ in rows.items()}
    keep = (cols["t_s"] >= case.log_start_s) & (cols["t_s"] <= t_end)
    cols = {c: v_[keep] for c, v_ in cols.items()}
    order = np.argsort(cols["t_s"], kind="stable")
    cols = {c: v_[order] for c, v_ in cols.items()}
    if case.symmetric_pp_rows:
        pp = cols["kind"] == "particle"
        mir = {c: v_[pp].copy() for c, v_ in cols.items()}
        mir["id_i"], mir["id_j"] = mir["id_j"], mir["id_i"]
        mir["vx_mps"] = mir["vx_mps"] * 1.01
        cols = {c: np.concatenate([cols[c], mir[c]]) for c in cols}
    cols["crosses_junction"] = np.zeros(cols["t_s"].size, bool)
    return cols


def _log_meta(case: SyntheticCase, pas: _Passages, t_end: float, seed: int) -> dict:
    """Collision log metadata: layout, units, material, gas velocity, log window, provenance."""
    edges = np.asarray(case.edges_m, float)
    n_cls, L = pas.n_cls, case.straight_length_m
    layout = {"format_version": 1, "name": case.name, "pipe": {"diameter_m": case.pipe_diameter_m},
              "solids": {"psd": {"edges_m": edges.tolist(), "mass_fractions": [1.0 / n_cls] * n_cls}},
              "segments": ([{"kind": "straight", "length_m": L, "inclination_deg": 0.0},
                            {"kind": "bend", "deflection_deg": case.deflection_deg, "radius_m": case.bend_radius_m},
                            {"kind": "straight", "length_m": L, "inclination_deg": 0.0}] if pas.bend else
                           [{"kind": "straight", "length_m": case.entry_length_m, "inclination_deg": 0.0},
                            {"kind": "straight", "length_m": L, "inclination_deg": 0.0}])}
    units = {"t_s": "s", "d_i_m": "m", "d_j_m": "m", "x_m": "m", "y_m": "m", "z_m": "m", "s_m": "m",
             "vn_mps": "m/s", "vt_mps": "m/s", "vx_mps": "m/s", "vy_mps": "m/s", "vz_mps": "m/s"}
    return {"format_version": 1, "complete": case.complete, "units": units,
            "case": {"name": case.name, "layout": layout}, "layout": layout, "material": SYNTHETIC_MATERIAL,
            "u_gas_mps": case.u_gas_mps, "solids_fraction_mean": case.solids_fraction,
            "t_log_start_s": case.log_start_s, "t_log_end_s": t_end,
            "provenance": {**provenance("fitting.synthetic", seed=seed, deterministic=True), "synthetic": True}}


def _write_collisions(log: Path, cols: dict, meta: dict) -> None:
    """The collision log Parquet file (positions zero: synthetic contacts have none)."""
    for c in ("x_m", "y_m", "z_m"):
        cols[c] = np.zeros(cols["t_s"].size)
    types = {"kind": pa.string(), "segment_kind": pa.string(), "segment_index": pa.int32(), "id_i": pa.int64(),
             "id_j": pa.int64(), "crosses_junction": pa.bool_()}
    order_cols = ["t_s", "kind", "id_i", "id_j", "d_i_m", "d_j_m", "segment_index", "segment_kind", "x_m", "y_m",
                  "z_m", "s_m", "vn_mps", "vt_mps", "vx_mps", "vy_mps", "vz_mps", "crosses_junction"]
    table = pa.table({c: pa.array(cols[c], type=types.get(c, pa.float64())) for c in order_cols})
    table = table.replace_schema_metadata({"attrition": json.dumps(meta)})
    pq.write_table(table, log)


def _write_residence(path: Path, pas: _Passages, t_end: float) -> None:
    """Residence Parquet file: one row per particle and segment entered by ``t_end`` (exit NaN
    if still inside then)."""
    n, n_seg = pas.n, len(pas.seg_len)
    ids = np.concatenate([pas.pid] * n_seg)
    res_exit = np.concatenate(pas.t_exit)
    res_enter = np.concatenate(pas.t_enter)
    started = res_enter <= t_end
    res_exit = np.where(res_exit > t_end, np.nan, res_exit)
    rtab = pa.table({"id": pa.array(ids[started]), "d_m": pa.array(np.concatenate([pas.d] * n_seg)[started]),
                     "segment_index": pa.array(np.repeat(np.arange(n_seg, dtype=np.int32), n)[started]),
                     "segment_kind": pa.array(np.repeat(np.array(pas.kinds), n)[started]),
                     "t_enter_s": pa.array(res_enter[started]), "t_exit_s": pa.array(res_exit[started])})
    pq.write_table(rtab.replace_schema_metadata({"attrition": json.dumps({"format_version": 1})}), path)


def truth_value(truth: dict, segment_kind: str, collision_kind: str, name: str, u: float, d_m: float,
                theta: float = 90.0) -> float:
    tr = truth[segment_kind][collision_kind]
    p = tr["rate_per_s"] if name == "rate_per_s" else tr["params"][name]
    return float(law(p, u, d_m, theta))
