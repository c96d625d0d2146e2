"""Fit machine functions (docs/formats.md section 3) from CFD-DEM collision logs.

Per case, segment kind (straight, bend, and entry and post_bend below; bends also per
deflection), collision kind (wall, particle) and size class ("group"):

* impact velocity: normal velocity of the contacts faster than the censor threshold
  (fitting.censoring); lognormal / Weibull / gamma by MLE, best AIC, KS distance reported;
  tangential velocity summarised;
* waiting time: per passage of a particle through a segment, the spells entry -> first
  collision -> ... (observed) and last collision -> exit (right-censored), exponential /
  Weibull / gamma by censored MLE; ``rate_per_s`` = impacts / residence time (residence from
  residence.parquet, clipped to the logging window);
* bends, wall: ``collisions_per_passage`` = mean impacts per completed bend passage;
* straights after a bend, wall ("post-bend"): particles thrown against the outer wall in the
  bend keep bouncing along the next straight, with an impact density that decays with the
  distance x from the bend exit. Per complete passage of such a straight (length L): the
  impacts in excess of the upstream-straight rate, N_L, and the decay length lambda of a
  truncated exponential density exp(-x/lambda) on [0, L] (maximum likelihood, with the known
  share of uniform upstream-rate impacts as a mixture component); reported as
  N_inf = N_L / (1 - exp(-L/lambda)),
  the count of an unbounded straight. The straight wall *rate* (and waiting times) then come
  from the straights not downstream of a bend; impact velocities from all straights. The excess
  impacts get a normal-velocity law of their own (format 6): their mean and variance from the
  mixture's raw moments with the upstream impacts' (share w_up) taken out,
  m_k = (M_k - w_up m_k,up) / (1 - w_up), the straight wall family matched to them by moments;
* bends: ``velocity_ratio`` = mean exit speed / mean entry speed over all bend passages when
  residence.parquet carries ``v_enter_mps``/``v_exit_mps``; for older logs, mean particle speed
  in the first 10 D of the straight after the bend / in the last 10 D before it (speeds from
  the events' vx, vy, vz; the whole straight if fewer than 10 events fall in the window);
* straights after a bend, particle-particle, with ``FitOptions.post_bend_particle`` (``fitting fit
  --post-bend-particle``; segment kind ``post_bend``, with the deflection of the bend upstream;
  format 3): the pp rate there is several times the upstream one, so those
  contacts form their own groups and the straight pp law comes from the other straights;
  ``axial_speed_mps`` = length / residence per complete passage lets the predictor keep the
  impacts per passage where its 1D particles are faster;
* developed and entry straights, with ``FitOptions.developed_from_m`` (``fitting fit
  --developed-from-m X``, format 5): the straight laws come only from straights that start at
  least X from the inlet and do not follow a bend (a long straight case split at X); the feed
  straights before give segment kind ``entry`` (particles not yet settled into the developed
  motion), and the post-bend excess is counted over the developed wall rate of the same gas
  velocity and size class (cases without bends are fitted first);
* waiting-time laws: a renewal family is kept only if its long-run rate (1 / mean wait) is the
  count rate of every group within ``RENEWAL_RATE_TOLERANCE``; else Poisson at the count rate
  (short, non-stationary passages: settling from the feed, bouncing after a bend);
* particle-particle: partner size distribution over the size classes.

Particle-particle rows are deduplicated by (pair, time) and counted for *both* particles,
so logs written with one row per contact or one row per particle give the same result.

Across groups, one family per (segment kind, collision kind) - the one with the least total
AIC - is correlated with power laws (fitting.correlations). Particle-particle rates are
scaled to ``reference_solids_fraction`` (the mean of the cases' solids fractions) before
correlating: rate_ref = rate * phi_ref / phi_local, phi_local the solids fraction of the group's
own segments (the case mean times the residence table's particle volume per metre there over its
line mean; the case mean when the log lacks segment lengths). In the
sweep's elbows phi_local is 1.2-1.6 times the case mean in and after the bends, 0.75 in the feed straights. Bootstrap: ``n_boot`` resamples of the
events within every group, one seeded generator per group (seed and group key).
"""
from __future__ import annotations

import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

from fitting import distributions as dist
from fitting.censoring import G_MPS2, group_threshold_mps, pressing_acceleration_mps2
from fitting.correlations import fit_power_law
from fitting.logs import COLLISION_KINDS, SEGMENT_KINDS, CaseLog, read_log
from predictor.provenance import PROJECT_VERSION, provenance
from predictor.validation import InputError

MF_FORMAT_VERSION = 6  # 2: correlations.straight.post_bend; 3: correlations.post_bend.particle; 4: exp_theta2;
#                        5: correlations.straight.developed_from_m and segment kind entry;
#                        6: correlations.straight.post_bend.impact_velocity (the excess impacts' own law)


def _has_curvature(node) -> bool:
    """True if any correlation below ``node`` carries a deflection curvature exp_theta2 (format 4)."""
    if isinstance(node, dict):
        return "exp_theta2" in node or any(_has_curvature(v) for v in node.values())
    if isinstance(node, list):
        return any(_has_curvature(v) for v in node)
    return False


def format_version_of(corr: dict) -> int:
    """Lowest format that holds these correlations: 6 with an impact-velocity law of the post-bend
    excess impacts, 5 with developed-straight laws, 4 with a deflection curvature, 3 with post-bend
    particle-particle laws, else 2."""
    if "impact_velocity" in corr.get("straight", {}).get("post_bend", {}):
        return 6
    if "developed_from_m" in corr.get("straight", {}):
        return 5
    return 4 if _has_curvature(corr) else 3 if "post_bend" in corr else 2


# segment kinds of the fitted laws: the log's two, plus the straights right after a bend for
# particle-particle contacts (their rate there is several times the upstream one), and with
# developed-straight laws the feed straights (segment kind entry, format 5)
FIT_SEGMENT_KINDS = SEGMENT_KINDS + ("post_bend", "entry")
POST_BEND = 2
ENTRY = 3
DEFLECTED_KINDS = ("bend", "post_bend")   # laws that depend on a deflection (post_bend: of the bend upstream)
DEFLECTED = tuple(FIT_SEGMENT_KINDS.index(k) for k in DEFLECTED_KINDS)   # their codes
RENEWAL_RATE_TOLERANCE = 0.1  # |1 / mean fitted wait / count rate - 1| allowed in every group
VELOCITY_WINDOW_DIAMETERS = 10.0
MIN_EXCESS_SHARE = 0.2   # post-bend excess impacts' share below which they get no velocity law of their own
QUANTILE_P = tuple((i - 0.5) / 100.0 for i in range(1, 101))


@dataclass
class FitOptions:
    n_boot: int = 200
    seed: int = 1
    min_samples: int = 30
    censor_threshold_mps: float | None = None   # override of the physical threshold
    deterministic: bool = False
    post_bend_particle: bool = False  # pp laws of the straights after a bend apart (format 3)
    # straight laws from developed straights only (format 5): straight segments that start at least
    # this far from the inlet and do not follow a bend; the feed straights before give the laws of
    # segment kind entry, and the post-bend excess is counted over the developed rate at the same
    # gas velocity and size class
    developed_from_m: float | None = None


@dataclass
class Group:
    case: str
    u_gas_mps: float
    solids_fraction: float
    segment_kind: str
    deflection_deg: float | None
    collision_kind: str
    cls: int
    d_lo_m: float
    d_hi_m: float
    d_rep_m: float
    threshold_mps: float
    threshold_source: str
    vn: np.ndarray = field(repr=False)
    vt: np.ndarray = field(repr=False)
    spells: np.ndarray = field(repr=False)
    observed: np.ndarray = field(repr=False)
    n_contacts: int = 0
    n_impacts: int = 0          # impacts counted for the rate (pp: both particles)
    n_pairs_inside: int = 0     # pp contacts with both particles in this group (counted twice)
    exposure_s: float = 0.0
    n_unmatched: int = 0
    passages_counts: np.ndarray | None = field(default=None, repr=False)
    partner_counts: list | None = None
    partner_d_mean_m: float | None = None
    lengths_m: tuple = ()       # lengths of the segments whose passages made the group (straights)
    axial_speeds: np.ndarray | None = field(default=None, repr=False)  # post_bend: L / residence per passage
    vn_upstream: np.ndarray | None = field(default=None, repr=False)  # straight wall: impacts not after a bend
    solids_fraction_local: float | None = None  # of all particles in the group's segments (residence)
    imp: dict = field(default_factory=dict)
    wait: dict = field(default_factory=dict)
    boot_cache: dict = field(default_factory=dict, repr=False)
    rng: np.random.Generator | None = field(default=None, repr=False)

    @property
    def key(self) -> tuple:
        return (self.case, self.segment_kind, self.deflection_deg or 0.0, self.collision_kind, self.cls)

    @property
    def n(self) -> int:
        return int(self.vn.size)

    @property
    def rate_per_s(self) -> float:
        return self.n_impacts / self.exposure_s if self.exposure_s > 0 else float("nan")


def _rng(seed: int, key: tuple) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(repr(key).encode())])


def _classes(d: np.ndarray, edges: np.ndarray) -> np.ndarray:
    cls = np.searchsorted(edges, d, side="right") - 1
    cls = np.where(d == edges[-1], edges.size - 2, cls)
    cls = np.where(np.isfinite(d) & (cls >= 0) & (cls < edges.size - 1), cls, -1)
    return cls.astype(np.int64)


def _contacts(log: CaseLog) -> dict[str, np.ndarray]:
    """Window the events and expand particle-particle contacts to both particles.

    Consumes ``log.ev`` column by column (memory: one copy of the needed columns at a time)."""
    ev = log.ev
    win = (ev["t_s"] >= log.t_start_s) & (ev["t_s"] <= log.t_end_s)
    wall_idx = np.flatnonzero(win & (ev["kind"] == 0))
    pp_idx = np.flatnonzero(win & (ev["kind"] == 1))
    del win
    ids_i = ev["id_i"][pp_idx].astype(np.int64)
    ids_j = ev["id_j"][pp_idx].astype(np.int64)
    t_pp = ev["t_s"][pp_idx]
    a, b = np.minimum(ids_i, ids_j), np.maximum(ids_i, ids_j)
    order = np.lexsort((t_pp, b, a))
    dup = np.zeros(order.size, dtype=bool)
    if order.size > 1:
        sa, sb, st = a[order], b[order], t_pp[order]
        dup[1:] = (sa[1:] == sa[:-1]) & (sb[1:] == sb[:-1]) & (st[1:] == st[:-1])
    pp_idx = pp_idx[np.sort(order[~dup])]
    mir_idx = pp_idx[ev["id_j"][pp_idx] >= 0]
    del ids_i, ids_j, t_pp, a, b, order, dup
    swap = {"id_i": "id_j", "id_j": "id_i", "d_i_m": "d_j_m", "d_j_m": "d_i_m"}
    ev = dict(ev)
    log.ev = None
    speed = np.sqrt(ev.pop("vx_mps") ** 2 + ev.pop("vy_mps") ** 2 + ev.pop("vz_mps") ** 2)
    ev.pop("kind", None)
    if "s_m" not in ev:
        ev["s_m"] = np.full(ev["t_s"].size, np.nan)
    out = {}
    for c in ("t_s", "segment_index", "segment_kind", "s_m", "vn_mps", "vt_mps", "id_i", "d_i_m", "d_j_m"):
        src_mirror = ev[swap.get(c, c)][mir_idx]
        out[c] = np.concatenate([ev[c][wall_idx], ev[c][pp_idx], src_mirror])
        if c not in swap:
            del ev[c]          # consumed: free it before the next column is copied
    n_w, n_p, n_m = wall_idx.size, pp_idx.size, mir_idx.size
    out["speed_mps"] = np.concatenate([speed[wall_idx], speed[pp_idx], np.full(n_m, np.nan)])
    del speed
    out["kind"] = np.concatenate([np.zeros(n_w, np.int8), np.ones(n_p + n_m, np.int8)])
    out["mirror"] = np.concatenate([np.zeros(n_w + n_p, bool), np.ones(n_m, bool)])
    out["segment_kind"] = out["segment_kind"].astype(np.int8)
    out["id_i"] = out["id_i"].astype(np.int64)
    return out


def _deflection_of(seg_index: np.ndarray, seg_kind: np.ndarray, log: CaseLog) -> np.ndarray:
    defl = np.zeros(seg_index.size)
    for s, th in log.deflection_by_segment.items():
        defl[(seg_index == s) & (seg_kind == 1)] = th
    return defl


def _passages(log: CaseLog, c: dict[str, np.ndarray]) -> np.ndarray:
    """Index of the residence row (passage) of every contact, -1 if none matches: the last
    passage of the same particle and segment that started at or before the contact and had
    not ended. Keys with one passage (the usual once-through line) are matched with
    searchsorted; keys with several passages go through pandas.merge_asof."""
    r = log.res
    rid = np.asarray(r["id"], np.int64)
    rseg = np.asarray(r["segment_index"], np.int64)
    t_enter = np.asarray(r["t_enter_s"], float)
    t_exit = np.asarray(r["t_exit_s"], float)
    n_seg = int(max(rseg.max(initial=0), int(c["segment_index"].max(initial=0)))) + 1
    rkey = rid * n_seg + rseg
    ro = np.lexsort((t_enter, rkey))
    rk = rkey[ro]
    ckey = c["id_i"] * n_seg + c["segment_index"].astype(np.int64)
    lo = np.searchsorted(rk, ckey, side="left")
    hi = np.searchsorted(rk, ckey, side="right")
    out = np.full(ckey.size, -1, dtype=np.int64)
    one = (hi - lo) == 1
    cand = ro[lo[one]]
    out[np.flatnonzero(one)] = np.where(t_enter[cand] <= c["t_s"][one], cand, -1)
    multi = np.flatnonzero((hi - lo) > 1)
    if multi.size:
        rmask = np.isin(rkey, np.unique(ckey[multi]))
        right = pd.DataFrame({"t_enter_s": t_enter[rmask], "key": rkey[rmask],
                              "ridx": np.flatnonzero(rmask)}).sort_values("t_enter_s", kind="stable")
        left = pd.DataFrame({"t_s": c["t_s"][multi], "key": ckey[multi], "row": multi}).sort_values("t_s", kind="stable")
        m = pd.merge_asof(left, right, left_on="t_s", right_on="t_enter_s", by="key", direction="backward")
        ok = m["ridx"].notna().to_numpy()
        out[m["row"].to_numpy()[ok]] = m["ridx"].to_numpy()[ok].astype(np.int64)
    matched = np.flatnonzero(out >= 0)
    te = t_exit[out[matched]]
    late = c["t_s"][matched] > np.where(np.isfinite(te), te, np.inf)
    out[matched[late]] = -1
    return out


def entry_straights(log: CaseLog, opts: FitOptions) -> list[int]:
    """Straight segments that give the entry laws with ``FitOptions.developed_from_m``: those that
    start closer than that to the inlet and do not follow a bend (feed straights)."""
    if opts.developed_from_m is None:
        return []
    if log.segment_s_edges_m is None:
        raise InputError(str(log.path), "metadata.case.layout.segments", None,
                         "--developed-from-m needs the layout's segment lengths in the log's metadata")
    n_seg = log.segment_s_edges_m.size - 1
    return [j for j in range(n_seg) if j not in log.deflection_by_segment and (j - 1) not in log.deflection_by_segment
            and float(log.segment_s_edges_m[j]) < opts.developed_from_m - 1e-9]


@dataclass
class _CaseData:
    """One case's contacts and passages, from which ``case_groups`` cuts its groups."""

    log: CaseLog
    edges: np.ndarray
    opts: FitOptions
    c: dict                 # contacts (_contacts); segment kinds relabelled post_bend / entry below
    cls: np.ndarray         # size class of every contact (-1: outside the classes)
    defl: np.ndarray        # deflection of every contact's segment, deg (post_bend: of the bend upstream)
    passage: np.ndarray     # residence row of every contact (-1: none)
    r_seg: np.ndarray       # residence: segment index of every passage
    r_cls: np.ndarray       # size class of every passage
    r_sk: dict              # segment kind of every passage, by collision kind (-1: not used)
    r_defl_k: dict          # deflection of every passage, by collision kind
    t_enter: np.ndarray
    t_exit: np.ndarray
    start: np.ndarray       # passage clipped to the logging window
    end: np.ndarray
    complete: np.ndarray    # passage entirely inside the logging window
    pb_segs: list           # straights directly downstream of a bend


def _case_summary(log: CaseLog, c: dict, cls: np.ndarray, n_rows: int) -> None:
    """The case's summary in the output (``log.summary``), and a note on contacts outside the size classes."""
    log.summary = {"case": log.name, "u_gas_mps": log.u_gas_mps, "solids_fraction_mean": log.solids_fraction,
                   "t_log_s": [log.t_start_s, log.t_end_s], "rows": n_rows,
                   "contacts_in_window": int(c["t_s"].size - c["mirror"].sum()),
                   "contacts_outside_size_classes": int((cls < 0).sum()),
                   "material_source": "log metadata" if log.material else "reference",
                   "wall_roughness_deg": log.wall_roughness_deg,
                   "wall_roughness_relative": log.wall_roughness_relative,
                   "notes": log.notes}
    if log.summary["contacts_outside_size_classes"]:
        log.notes.append(f"{log.summary['contacts_outside_size_classes']} contacts have diameters outside "
                         f"the size classes and are not used")


def _case_data(log: CaseLog, edges: np.ndarray, opts: FitOptions) -> _CaseData:
    """The case's contacts with their classes, deflections and passages, and its passages' windows."""
    n_rows = int(log.ev["t_s"].size)
    c = _contacts(log)  # frees log.ev: the contacts hold what is needed from here on
    cls = _classes(c["d_i_m"], edges)
    _case_summary(log, c, cls, n_rows)
    defl = _deflection_of(c["segment_index"], c["segment_kind"], log)
    passage = _passages(log, c)

    r = log.res
    r_cls = _classes(np.asarray(r["d_m"], float), edges)
    r_defl = _deflection_of(np.asarray(r["segment_index"]), r["segment_kind"], log)
    t_enter = np.asarray(r["t_enter_s"], float)
    t_exit = np.asarray(r["t_exit_s"], float)
    start = np.maximum(t_enter, log.t_start_s)
    end = np.minimum(np.where(np.isfinite(t_exit), t_exit, log.t_end_s), log.t_end_s)
    complete = (t_enter >= log.t_start_s) & np.isfinite(t_exit) & (t_exit <= log.t_end_s)
    # straights directly downstream of a bend (post-bend law), when the layout's arc lengths are known
    pb_segs = [] if log.segment_s_edges_m is None else \
        sorted(j + 1 for j in log.deflection_by_segment if j + 1 < log.segment_s_edges_m.size - 1)
    return _CaseData(log=log, edges=edges, opts=opts, c=c, cls=cls, defl=defl, passage=passage,
                     r_seg=np.asarray(r["segment_index"]), r_cls=r_cls,
                     r_sk={0: np.asarray(r["segment_kind"]), 1: np.asarray(r["segment_kind"]).copy()},
                     r_defl_k={0: r_defl, 1: r_defl.copy()}, t_enter=t_enter, t_exit=t_exit,
                     start=start, end=end, complete=complete, pb_segs=pb_segs)


def _post_bend_particle_kind(cd: _CaseData) -> None:
    """Pp contacts and passages of the straights after a bend: segment kind post_bend, upstream bend's deflection."""
    log, c = cd.log, cd.c
    th_up = {j: float(log.deflection_by_segment[j - 1]) for j in cd.pb_segs}
    pp_pb = (c["kind"] == 1) & np.isin(c["segment_index"], cd.pb_segs)
    c["segment_kind"][pp_pb] = POST_BEND
    cd.defl[pp_pb] = [th_up[int(j)] for j in c["segment_index"][pp_pb]]
    r_pb_rows = np.isin(cd.r_seg, cd.pb_segs)
    cd.r_sk[1] = np.where(r_pb_rows, POST_BEND, cd.r_sk[1])
    cd.r_defl_k[1][r_pb_rows] = [th_up[int(j)] for j in cd.r_seg[r_pb_rows]]


def _entry_kind(cd: _CaseData, entry: list[int], valid: np.ndarray) -> np.ndarray:
    """Feed straights' contacts and passages: segment kind entry; returns the contacts still used."""
    # feed straights are not developed: their contacts form segment kind entry (wall and pp),
    # apart from the straight laws; the pp contacts of the straights after a bend are left out
    # (their wall impacts give the post-bend law) unless they form their own segment kind
    # (post_bend_particle)
    c = cd.c
    seg_c, seg_r = c["segment_index"], cd.r_seg
    c["segment_kind"][np.isin(seg_c, entry)] = ENTRY
    for kind in (0, 1):
        cd.r_sk[kind] = np.where(np.isin(seg_r, entry), ENTRY, cd.r_sk[kind])
    if not cd.opts.post_bend_particle:
        valid &= ~((c["kind"] == 1) & np.isin(seg_c, cd.pb_segs))
        cd.r_sk[1] = np.where(np.isin(seg_r, cd.pb_segs), -1, cd.r_sk[1])
    cd.log.summary["entry_straights"] = [int(j) for j in entry]
    return valid


def _censor_threshold(cd: _CaseData, idx: np.ndarray, sk: int, coll: str, d_geo_m: float) -> tuple[float, str]:
    """A group's censor threshold (m/s) and its source: given, else physical under g (bend wall: v^2/R)."""
    opts, log, c = cd.opts, cd.log, cd.c
    if opts.censor_threshold_mps is not None:
        return float(opts.censor_threshold_mps), "command line --censor-threshold-mps"
    accel = G_MPS2
    if sk == 1 and coll == "wall":   # pressed on the outer wall; two particles are not
        sp = c["speed_mps"][idx]
        sp = sp[np.isfinite(sp)]
        radii = [log.bend_radius_by_segment.get(int(b)) for b in np.unique(c["segment_index"][idx])]
        radii = [r_ for r_ in radii if r_]
        if sp.size and radii:
            accel = pressing_acceleration_mps2(float(np.median(sp)), min(radii))
    thr, src = group_threshold_mps(log.material, coll, d_geo_m, accel)
    if accel > G_MPS2:
        src += f"; bend: v^2/R = {accel:.3g} m/s^2 instead of g"
    return thr, src


def _impacts(cd: _CaseData, idx: np.ndarray, k: int, thr: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A group's impacts (contacts at or above the threshold), its velocity sample and its pp pairs inside."""
    c = cd.c
    vn = c["vn_mps"][idx]
    keep = vn >= thr
    idx_k = idx[keep]          # impacts experienced by the particles of the group (rates)
    # velocity sample: one value per contact (a mirrored pp row duplicates its original when
    # both partners are of this class)
    dup = c["mirror"][idx_k] & (_classes(c["d_j_m"][idx_k], cd.edges) == k)
    idx_v = idx_k[~dup]
    return idx_k, idx_v, dup


def _skipped_group(cd: _CaseData, seg_kind: str, th: float | None, coll: str, k: int,
                   n_samples: int, n_contacts: int, reason: str) -> dict:
    """The record of a group that is not fitted (``skipped_groups``)."""
    edges = cd.edges
    return {"case": cd.log.name, "u_gas_mps": cd.log.u_gas_mps, "segment_kind": seg_kind, "deflection_deg": th,
            "collision_kind": coll, "d_lo_m": float(edges[k]), "d_hi_m": float(edges[k + 1]),
            "n_samples": n_samples, "n_contacts": n_contacts, "reason": reason}


def _new_group(cd: _CaseData, seg_kind: str, th: float | None, coll: str, k: int, idx: np.ndarray,
               idx_k: np.ndarray, idx_v: np.ndarray, dup: np.ndarray, thr: float, src: str) -> Group:
    """A group with its impact velocities and counts, and its seeded generator (no passages yet)."""
    log, c, edges = cd.log, cd.c, cd.edges
    g = Group(case=log.name, u_gas_mps=log.u_gas_mps, solids_fraction=log.solids_fraction,
              segment_kind=seg_kind, deflection_deg=th, collision_kind=coll, cls=int(k),
              d_lo_m=float(edges[k]), d_hi_m=float(edges[k + 1]),
              d_rep_m=float(np.exp(np.log(c["d_i_m"][idx_k]).mean())),
              threshold_mps=thr, threshold_source=src, vn=c["vn_mps"][idx_v].astype(float),
              vt=np.asarray(c["vt_mps"][idx_v], float), n_impacts=int(idx_k.size),
              n_pairs_inside=int(dup.sum()), spells=np.empty(0), observed=np.empty(0, bool),
              n_contacts=int(idx.size))
    g.rng = _rng(cd.opts.seed, g.key)
    return g


def _passage_mask(cd: _CaseData, sk: int, kind: int, k: int, th: float | None) -> np.ndarray:
    """Passages of this class and segment kind (and deflection) inside the logging window."""
    pmask = (cd.r_sk[kind] == sk) & (cd.r_cls == k) & (cd.end > cd.start)
    if sk in DEFLECTED:
        pmask &= cd.r_defl_k[kind] == th
    return pmask


def _split_post_bend(cd: _CaseData, g: Group, k: int, idx_k: np.ndarray, pmask: np.ndarray,
                     pb_rows: list) -> tuple[np.ndarray, np.ndarray, bool]:
    """Straight wall impacts and passages: those after a bend go to the post-bend law (``pb_rows``)."""
    r_pb = np.isin(cd.r_seg, cd.pb_segs)
    # upstream straights exist: they alone give the rate (developed ones: always, as the
    # post-bend straights are never developed)
    if cd.opts.developed_from_m is not None or np.any(pmask & ~r_pb):
        e_pb = np.isin(cd.c["segment_index"][idx_k], cd.pb_segs)
        pb_rows.append((k, idx_k[e_pb], pmask & r_pb))
        idx_k = idx_k[~e_pb]
        pmask &= ~r_pb
        g.n_impacts = int(idx_k.size)
        g.vn_upstream = cd.c["vn_mps"][idx_k].astype(float)
        return idx_k, pmask, True
    return idx_k, pmask, False


def _exposure(cd: _CaseData, g: Group, pidx: np.ndarray) -> None:
    """A group's residence time (s), its segments' lengths (m) and, after a bend, its axial speeds (m/s)."""
    log = cd.log
    g.exposure_s = float((cd.end[pidx] - cd.start[pidx]).sum())
    g.solids_fraction_local = _local_solids_fraction(cd, np.unique(cd.r_seg[pidx]).astype(int))
    if g.segment_kind != "bend" and log.segment_s_edges_m is not None:
        seg_of = cd.r_seg[pidx].astype(int)
        seg_len = np.diff(log.segment_s_edges_m)
        g.lengths_m = tuple(float(seg_len[j]) for j in np.unique(seg_of))
        if g.segment_kind == "post_bend":  # the mean axial speed there: 1D models get it wrong after a bend
            comp = cd.complete[pidx]
            g.axial_speeds = seg_len[seg_of[comp]] / (cd.t_exit[pidx][comp] - cd.t_enter[pidx][comp])


def _local_solids_fraction(cd: _CaseData, segs: np.ndarray) -> float | None:
    """Solids volume fraction in these segments: the case's ``solids_fraction_mean`` times the
    residence table's particle volume per unit pipe length there over its line mean (sum over every
    passage, all sizes, of (pi/6) d^3 x its residence in the logging window, per metre of centreline).
    The table gives the profile, the metadata the level (for the CFD-DEM logs the two agree: the
    table's line mean is the metadata's within 1 %). None without the layout's lengths."""
    log = cd.log
    if log.segment_s_edges_m is None or segs.size == 0:
        return None
    seg_len = np.diff(np.asarray(log.segment_s_edges_m, float))
    vol = np.pi / 6.0 * np.asarray(log.res["d_m"], float) ** 3 * np.clip(cd.end - cd.start, 0.0, None)
    per_seg = np.bincount(cd.r_seg.astype(int), weights=vol, minlength=seg_len.size)[:seg_len.size]
    here, line = per_seg[segs].sum() / seg_len[segs].sum(), per_seg.sum() / seg_len.sum()
    if not (line > 0 and np.isfinite(here)):
        return None
    return float(log.solids_fraction * here / line)


def _passage_statistics(cd: _CaseData, g: Group, idx_k: np.ndarray, pidx: np.ndarray) -> None:
    """A group's waiting-time spells per passage (last one censored) and, on bend walls, impacts per passage."""
    start, end = cd.start, cd.end
    ps = cd.passage[idx_k]
    matched = np.isin(ps, pidx)
    g.n_unmatched = int((~matched).sum())
    ps_m, t_m = ps[matched], cd.c["t_s"][idx_k][matched]
    pos = np.searchsorted(pidx, ps_m)
    o = np.lexsort((t_m, pos))
    pos, t_m = pos[o], t_m[o]
    prev = start[pidx][pos].copy()
    same = np.zeros(pos.size, bool)
    same[1:] = pos[1:] == pos[:-1]
    prev[1:][same[1:]] = t_m[:-1][same[1:]]
    obs = t_m - prev
    last = start[pidx].copy()
    np.maximum.at(last, pos, t_m)
    cen = end[pidx] - last
    spells = np.concatenate([obs, cen])
    observed = np.concatenate([np.ones(obs.size, bool), np.zeros(cen.size, bool)])
    pos_ok = spells > 0
    g.spells, g.observed = spells[pos_ok], observed[pos_ok]
    if g.segment_kind == "bend" and g.collision_kind == "wall":
        comp = cd.complete[pidx]
        counts = np.bincount(pos, minlength=pidx.size)
        g.passages_counts = counts[comp]


def _partners(cd: _CaseData, g: Group, idx_k: np.ndarray) -> None:
    """A particle-particle group's partner counts over the size classes and mean partner diameter (m)."""
    c = cd.c
    pc = _classes(c["d_j_m"][idx_k], cd.edges)
    g.partner_counts = np.bincount(pc[pc >= 0], minlength=cd.edges.size - 1).tolist()
    dj = c["d_j_m"][idx_k]
    dj = dj[np.isfinite(dj)]
    g.partner_d_mean_m = float(dj.mean()) if dj.size else None


def _contact_groups(cd: _CaseData, valid: np.ndarray) -> tuple[list[Group], list[dict], list, set]:
    """The case's fitted and skipped groups, post-bend rows and the groups that only feed the post-bend law."""
    c, edges, opts = cd.c, cd.edges, cd.opts
    d_geo = np.sqrt(edges[:-1] * edges[1:])
    groups, skipped = [], []
    pb_rows = []   # (class, impacts in post-bend straights, their passage mask)
    handled = set()  # groups that only feed the post-bend law
    key_df = pd.DataFrame({"sk": c["segment_kind"], "defl": cd.defl, "kind": c["kind"], "cls": cd.cls})
    for (sk, th, kind, k), idx in sorted(key_df[valid].groupby(["sk", "defl", "kind", "cls"]).indices.items()):
        idx = np.flatnonzero(valid)[idx]
        seg_kind, coll = FIT_SEGMENT_KINDS[sk], COLLISION_KINDS[kind]
        th = float(th) if sk in DEFLECTED else None
        thr, src = _censor_threshold(cd, idx, sk, coll, float(d_geo[k]))
        idx_k, idx_v, dup = _impacts(cd, idx, k, thr)
        if idx_v.size < opts.min_samples:
            skipped.append(_skipped_group(cd, seg_kind, th, coll, k, int(idx_v.size), int(idx.size),
                                          f"fewer than {opts.min_samples} impacts above the censor threshold "
                                          f"{thr:.3g} m/s"))
            continue
        g = _new_group(cd, seg_kind, th, coll, k, idx, idx_k, idx_v, dup, thr, src)
        pmask = _passage_mask(cd, sk, kind, k, th)
        if seg_kind == "straight" and coll == "wall" and cd.pb_segs:
            idx_k, pmask, split = _split_post_bend(cd, g, k, idx_k, pmask, pb_rows)
            if split and not np.any(pmask):   # a bend case with developed-straight laws: post-bend records only
                handled.add((seg_kind, th, coll, float(edges[k])))
                continue
        pidx = np.flatnonzero(pmask)
        _exposure(cd, g, pidx)
        if g.exposure_s <= 0:
            skipped.append(_skipped_group(cd, seg_kind, th, coll, k, g.n, int(idx.size),
                                          "no residence time for this class and segment kind in residence.parquet"))
            continue
        _passage_statistics(cd, g, idx_k, pidx)
        if coll == "particle":
            _partners(cd, g, idx_k)
        groups.append(g)
    return groups, skipped, pb_rows, handled


def _case_post_bend(cd: _CaseData, groups: list[Group], pb_rows: list, developed: dict | None) -> list[dict]:
    """The case's post-bend records: excess over its straight wall rate and impact velocities (or the
    developed ones at its velocity)."""
    log, c, edges, opts = cd.log, cd.c, cd.edges, cd.opts
    post_bend = []
    by_cls = {g.cls: g for g in groups if g.segment_kind == "straight" and g.collision_kind == "wall"}
    for k, idx_pb, pm in pb_rows:
        if opts.developed_from_m is not None:
            key = (float(log.u_gas_mps), int(k))
            if developed is None or key not in developed:
                raise InputError(str(log.path), "u_gas_mps", log.u_gas_mps,
                                 f"--developed-from-m: no developed straight of size class "
                                 f"[{edges[k]:g}, {edges[k + 1]:g}] m at this gas velocity among the logs, "
                                 "which the post-bend excess needs: add a straight case at this velocity")
            if idx_pb.size:
                d_rep = float(np.exp(np.log(c["d_i_m"][idx_pb]).mean()))
                up = SimpleNamespace(rate_per_s=developed[key].rate_per_s, vn_upstream=developed[key].vn, cls=int(k),
                                     d_lo_m=float(edges[k]), d_hi_m=float(edges[k + 1]), d_rep_m=d_rep)
                post_bend += _post_bend_records(log, c, cd.passage, idx_pb, pm & cd.complete, up, cd.pb_segs, opts)
        elif k in by_cls:
            post_bend += _post_bend_records(log, c, cd.passage, idx_pb, pm & cd.complete, by_cls[k], cd.pb_segs,
                                            opts)
    return post_bend


def _groups_without_contacts(cd: _CaseData, groups: list[Group], skipped: list[dict], handled: set) -> list[dict]:
    """Skipped-group records of the classes that passed through a segment kind without any contact."""
    edges = cd.edges
    out = []
    seen = {(s_["segment_kind"], s_["deflection_deg"], s_["collision_kind"], s_["d_lo_m"]) for s_ in skipped}
    seen |= {(g.segment_kind, g.deflection_deg, g.collision_kind, g.d_lo_m) for g in groups} | handled
    for kind, coll in enumerate(COLLISION_KINDS):
        rk = pd.DataFrame({"sk": cd.r_sk[kind], "defl": cd.r_defl_k[kind], "cls": cd.r_cls})[
            (cd.r_cls >= 0) & (cd.end > cd.start) & (cd.r_sk[kind] >= 0)]
        for sk, th, k in sorted(set(map(tuple, rk.drop_duplicates().to_numpy().tolist()))):
            sk, k = int(sk), int(k)
            th = float(th) if sk in DEFLECTED else None
            key = (FIT_SEGMENT_KINDS[sk], th, coll, float(edges[k]))
            if key not in seen:
                out.append(_skipped_group(cd, FIT_SEGMENT_KINDS[sk], th, coll, k, 0, 0,
                                          f"no {coll} contact of this class in this segment kind"))
    return out


def case_groups(log: CaseLog, edges: np.ndarray, opts: FitOptions,
                developed: dict | None = None) -> tuple[list[Group], list[dict], list, list]:
    """Groups of one case, the skipped groups, the bend velocity ratios and the post-bend records.
    ``developed`` ((u_gas_mps, class) -> the straight wall group of developed straights) gives the
    upstream rate and impact velocities of the post-bend excess with ``FitOptions.developed_from_m``."""
    ratios = _velocity_ratios(log, edges, opts)
    cd = _case_data(log, edges, opts)   # frees log.ev
    # particle-particle contacts after a bend form their own segment kind (post_bend, with the deflection
    # of the bend upstream); wall contacts stay straight ones (their post-bend excess is placed, below)
    if cd.pb_segs and opts.post_bend_particle:
        _post_bend_particle_kind(cd)
    valid = cd.cls >= 0
    entry = entry_straights(log, opts)
    if opts.developed_from_m is not None:
        valid = _entry_kind(cd, entry, valid)
    groups, skipped, pb_rows, handled = _contact_groups(cd, valid)
    post_bend = _case_post_bend(cd, groups, pb_rows, developed)
    # classes that passed through a segment kind but had no contact at all: report them too
    skipped += _groups_without_contacts(cd, groups, skipped, handled)
    return groups, skipped, ratios, post_bend


def truncated_exponential_decay_length_m(x_m: np.ndarray, L_m: float, uniform_fraction: float = 0.0) -> float:
    """MLE of lambda for positions x on [0, L] with density w/L + (1-w) exp(-x/lambda) / (lambda (1 - exp(-L/lambda)))
    (w = ``uniform_fraction``, the known share of uniform upstream-rate impacts); inf when the
    positions show no decay (the likelihood peaks at lambda >= 1e4 L)."""
    from scipy.optimize import minimize_scalar

    x = np.asarray(x_m, float)
    w = float(min(max(uniform_fraction, 0.0), 0.999))
    lo, hi = np.log(1e-4 * L_m), np.log(1e4 * L_m)

    def nll(log_lam):
        lam = np.exp(log_lam)
        dens = (1.0 - w) * np.exp(-x / lam) / (lam * -np.expm1(-L_m / lam)) + w / L_m
        return -float(np.sum(np.log(np.maximum(dens, 1e-300))))
    res = minimize_scalar(nll, bounds=(lo, hi), method="bounded", options={"xatol": 1e-6})
    return float("inf") if res.x > hi - 1e-3 else float(np.exp(res.x))


def _post_bend_records(log: CaseLog, c: dict, passage: np.ndarray, idx: np.ndarray, pmask: np.ndarray,
                       g: Group, pb_segs: list, opts: FitOptions) -> list[dict]:
    """Post-bend wall impacts of one size class, one record per straight after a bend (module docstring)."""
    r = log.res
    seg_r = np.asarray(r["segment_index"])
    dt = np.asarray(r["t_exit_s"], float) - np.asarray(r["t_enter_s"], float)
    r_up = g.rate_per_s
    out = []
    for j in pb_segs:
        rows = np.flatnonzero(pmask & (seg_r == j))
        if rows.size < 10:
            continue
        e = idx[np.isin(passage[idx], rows)]
        s0, s1 = float(log.segment_s_edges_m[j]), float(log.segment_s_edges_m[j + 1])
        L = s1 - s0
        x = np.clip(c["s_m"][e] - s0, 0.0, L)
        x = x[np.isfinite(x)]
        counts = np.bincount(np.searchsorted(rows, passage[e]), minlength=rows.size).astype(float)
        excess = counts - r_up * dt[rows]
        if x.size < opts.min_samples:
            continue
        w_up = float(np.clip(r_up * dt[rows].mean() / max(counts.mean(), 1e-12), 0.0, 0.999))
        lam = truncated_exponential_decay_length_m(x, L, w_up)
        n_L = max(float(excess.mean()), 0.0)
        frac = -np.expm1(-L / lam) if np.isfinite(lam) else 1.0
        rng = _rng(opts.seed, (log.name, "post_bend", j, g.cls))
        boot_n = dist.bootstrap_mean(rng, excess, opts.n_boot)
        # capped at 1e6 L (no decay) so that replicates stay finite
        boot_lam = dist.bootstrap_statistic(
            rng, x, lambda xs: min(truncated_exponential_decay_length_m(xs, L, w_up), 1e6 * L), opts.n_boot)
        boot_frac = np.where(np.isfinite(boot_lam), -np.expm1(-L / boot_lam), 1.0)
        boot_ninf = np.clip(boot_n, 0.0, None) / boot_frac
        th = log.deflection_by_segment[j - 1]
        vel = _excess_velocity(rng, c["vn_mps"][e].astype(float), w_up, g, opts)
        out.append({"case": log.name, "u_gas_mps": log.u_gas_mps, "deflection_deg": th, "segment_index": int(j),
                    "d_lo_m": g.d_lo_m, "d_hi_m": g.d_hi_m, "d_rep_m": g.d_rep_m, "length_m": L,
                    "n_passages": int(rows.size), "n_impacts": int(e.size),
                    "impacts_per_passage_in_segment": float(counts.mean()), "upstream_rate_per_s": r_up,
                    "impacts_per_passage": n_L / frac, "impacts_per_passage_ci95": dist.ci95(boot_ninf),
                    "decay_length_m": lam, "decay_length_ci95_m": dist.ci95(boot_lam),
                    "_boot_n": boot_ninf, "_boot_lam": boot_lam, **vel})
    return out


def _excess_velocity(rng, vn: np.ndarray, w_up: float, g, opts: FitOptions) -> dict:
    """Mean and variance of the normal velocity of the post-bend *excess* impacts: the straight's
    impacts there are a mixture of the upstream (developed) ones, share w_up, whose velocities are
    the upstream group's, and the excess ones thrown from the bend (fitting.distributions.excess_moments);
    bootstrap over the post-bend impacts. Empty without an upstream velocity sample, or when the
    excess is less than a fifth of the impacts there (its moments would be the noise of the rest)."""
    if w_up > 1.0 - MIN_EXCESS_SHARE:
        return {}
    known = getattr(g, "vn_upstream", None)
    if known is None or np.asarray(known).size < opts.min_samples:
        known = getattr(g, "vn", None)
    if known is None or np.asarray(known).size == 0 or vn.size < opts.min_samples:
        return {}
    k1, k2 = float(np.mean(known)), float(np.mean(np.square(known)))
    mean, var = dist.excess_moments(vn, w_up, k1, k2)
    if not np.isfinite(mean):
        return {}
    boot = np.array([dist.excess_moments(vn[rng.integers(0, vn.size, vn.size)], w_up, k1, k2)
                     for _ in range(opts.n_boot)])
    return {"excess_vn_mean_mps": mean, "excess_vn_var_mps2": var, "upstream_vn_mean_mps": k1,
            "excess_vn_mean_ci95_mps": dist.ci95(boot[:, 0]), "_boot_vm": boot[:, 0], "_boot_vv": boot[:, 1]}


def _post_bend_correlation(records: list[dict], family: str | None = None) -> dict | None:
    """Power laws of N_inf and lambda in u, d and the upstream bend's deflection, and of the excess
    impacts' velocity law in ``family`` (the straight wall law's)."""
    recs = [r for r in records if np.isfinite(r["decay_length_m"]) and r["impacts_per_passage"] > 0]
    if not recs:
        return None
    u = np.array([r["u_gas_mps"] for r in recs])
    d = np.array([r["d_rep_m"] for r in recs])
    th = np.array([r["deflection_deg"] for r in recs], float)
    w = np.array([r["n_passages"] for r in recs], float)
    n = fit_power_law(u, d, th, np.array([r["impacts_per_passage"] for r in recs]), w,
                      np.array([r["_boot_n"] for r in recs]))
    lam = fit_power_law(u, d, th, np.array([r["decay_length_m"] for r in recs]), w,
                        np.array([r["_boot_lam"] for r in recs]))
    if n is None or lam is None:
        return None
    out = {"impacts_per_passage": n, "decay_length_m": lam,
           "fitted_length_m": [min(r["length_m"] for r in recs), max(r["length_m"] for r in recs)],
           "n_records": len(recs)}
    vel = _excess_velocity_correlation(recs, family)
    if vel is not None:
        out["impact_velocity"] = vel
    return out


def _excess_velocity_correlation(recs: list[dict], family: str | None) -> dict | None:
    """Power laws in u, d and the upstream deflection of the excess impacts' velocity law, in the
    straight wall law's family, its parameters matched to each record's mean and variance
    (fitting.distributions.moment_params); None when a record lacks them or there is no family."""
    recs = [r for r in recs if "excess_vn_mean_mps" in r]
    if family is None or len(recs) < 2:
        return None
    u = np.array([r["u_gas_mps"] for r in recs])
    d = np.array([r["d_rep_m"] for r in recs])
    th = np.array([r["deflection_deg"] for r in recs], float)
    w = np.array([r["n_impacts"] for r in recs], float)
    pars = dist.moment_params(family, [r["excess_vn_mean_mps"] for r in recs], [r["excess_vn_var_mps2"] for r in recs])
    vm = np.array([r["_boot_vm"] for r in recs])
    vv = np.array([r["_boot_vv"] for r in recs])
    ok = np.isfinite(vm) & np.isfinite(vv) & (vm > 0) & (vv > 0)
    boot = dist.moment_params(family, np.where(ok, vm, 1.0), np.where(ok, vv, 1.0))
    params = {}
    for name in dist.IMPACT_PARAMS[family]:
        law = fit_power_law(u, d, th, pars[name], w, np.where(ok, boot[name], np.nan))
        if law is None:
            return None
        params[name] = law
    return {"family": family, "params": params, "n_records": len(recs),
            "method": "excess impacts of the post-bend straights: mixture moments over the upstream impacts"}


def _velocity_ratios(log: CaseLog, edges: np.ndarray, opts: FitOptions) -> list[dict]:
    res = getattr(log, "res", None)
    if res is not None and "v_enter_mps" in res and "v_exit_mps" in res:
        return _velocity_ratios_from_passages(log, edges, opts)
    return _velocity_ratios_from_events(log, edges, opts)


def _ratio_record(log: CaseLog, opts: FitOptions, b: int, k: int, th: float, edges: np.ndarray,
                  vb: np.ndarray, va: np.ndarray, d_m: np.ndarray, estimator: str) -> dict:
    """One bend velocity ratio (mean speed after / before) with its bootstrap interval."""
    rng = _rng(opts.seed, (log.name, "velocity_ratio", b, k))
    boot = dist.bootstrap_mean(rng, va, opts.n_boot) / dist.bootstrap_mean(rng, vb, opts.n_boot)
    return {"case": log.name, "u_gas_mps": log.u_gas_mps, "deflection_deg": th, "segment_index": int(b),
            "d_lo_m": float(edges[k]), "d_hi_m": float(edges[k + 1]), "d_rep_m": float(np.exp(np.log(d_m).mean())),
            "velocity_ratio": float(va.mean() / vb.mean()), "ci95": dist.ci95(boot),
            "v_in_mps": float(vb.mean()), "v_out_mps": float(va.mean()),
            "n_in": int(vb.size), "n_out": int(va.size), "estimator": estimator, "_boot": boot}


def _velocity_ratios_from_passages(log: CaseLog, edges: np.ndarray, opts: FitOptions) -> list[dict]:
    """Bend velocity ratio = mean exit speed / mean entry speed over all complete bend passages
    (residence.parquet v_enter_mps, v_exit_mps), per size class."""
    r = log.res
    cls = _classes(r["d_m"], edges)
    done = np.isfinite(r["t_exit_s"]) & np.isfinite(r["v_enter_mps"]) & np.isfinite(r["v_exit_mps"])
    done &= (r["t_enter_s"] >= log.t_start_s) & (r["v_enter_mps"] > 0)
    out = []
    for b, th in sorted(log.deflection_by_segment.items()):
        for k in range(edges.size - 1):
            m = done & (r["segment_index"] == b) & (cls == k)
            if m.sum() < 10:
                continue
            out.append(_ratio_record(log, opts, b, k, th, edges, r["v_enter_mps"][m], r["v_exit_mps"][m], r["d_m"][m],
                                     "mean exit / entry speed over all bend passages (residence.parquet)"))
    return out


def _velocity_ratios_from_events(log: CaseLog, edges: np.ndarray, opts: FitOptions) -> list[dict]:
    ev = log.ev
    win = (ev["t_s"] >= log.t_start_s) & (ev["t_s"] <= log.t_end_s)
    speed = np.sqrt(ev["vx_mps"] ** 2 + ev["vy_mps"] ** 2 + ev["vz_mps"] ** 2)
    cls = _classes(ev["d_i_m"], edges)
    seg = ev["segment_index"]
    s = ev["s_m"]
    w = VELOCITY_WINDOW_DIAMETERS * log.pipe_diameter_m if log.pipe_diameter_m else 0.5
    out = []
    for b, th in sorted(log.deflection_by_segment.items()):
        if log.segment_s_edges_m is not None and b + 1 < log.segment_s_edges_m.size:
            s_in, s_out = log.segment_s_edges_m[b], log.segment_s_edges_m[b + 1]
        else:
            in_b = win & (seg == b)
            if not in_b.any():
                continue
            s_in, s_out = float(s[in_b].min()), float(s[in_b].max())
        for k in range(edges.size - 1):
            base = win & (cls == k) & np.isfinite(speed) & (ev["segment_kind"] == 0)
            before_all = base & (seg == b - 1)
            after_all = base & (seg == b + 1)
            before = before_all & (s >= s_in - w)
            after = after_all & (s <= s_out + w)
            estimator = f"mean speed within {w:.3g} m of the bend"
            if before.sum() < 10 or after.sum() < 10:
                before, after = before_all, after_all
                estimator = "mean speed over the whole straight before / after the bend"
            if before.sum() < 10 or after.sum() < 10:
                continue
            out.append(_ratio_record(log, opts, b, k, th, edges, speed[before], speed[after], ev["d_i_m"][before],
                                     estimator))
    return out


# ----------------------------------------------------------------------------- per-group fits
def _fit_group(g: Group, opts: FitOptions) -> None:
    g.imp = dist.fit_candidates(g.vn)
    n_obs = int(g.observed.sum())
    if n_obs >= opts.min_samples:
        g.wait = dist.fit_candidates(g.spells, g.observed)
    else:
        g.wait = {"exponential": dist.fit_family("exponential", g.spells, g.observed)} if n_obs else {}


def _pair_inflation(g: Group) -> float:
    """A pp contact with both particles in the group adds 2 to its count: var(N) = n1 + 4 n2
    while resampling treats the N = n1 + 2 n2 impacts as independent; widen accordingly."""
    n2 = g.n_pairs_inside
    n1 = max(g.n_impacts - 2 * n2, 0)
    return float(np.sqrt((n1 + 4 * n2) / max(n1 + 2 * n2, 1)))


def _boot(g: Group, what: str, family: str, opts: FitOptions) -> np.ndarray:
    key = (what, family)
    if key not in g.boot_cache:
        g.boot_cache[key] = _boot_raw(g, what, family, opts)
        f = _pair_inflation(g)
        reps = g.boot_cache[key]
        centre = np.median(reps, axis=0)
        if what in ("rate", "wait") and f != 1.0 and np.all(centre > 0):  # (a rate of 0 has nothing to widen)
            g.boot_cache[key] = centre * (reps / centre) ** f
    return g.boot_cache[key]


def _boot_raw(g: Group, what: str, family: str, opts: FitOptions) -> np.ndarray:
    if what == "imp":
        return dist.bootstrap_family(g.rng, family, g.vn, None, opts.n_boot)
    if what == "wait":
        return dist.bootstrap_family(g.rng, family, g.spells, g.observed, opts.n_boot, point=g.wait[family].params)
    if what == "rate":
        if not g.observed.any():
            return np.full(opts.n_boot, g.rate_per_s)
        spell_rate = dist.fit_family("exponential", g.spells, g.observed).params["rate_per_s"]
        return dist.bootstrap_ratio(g.rng, g.observed.astype(float), g.spells, opts.n_boot) * (g.rate_per_s / spell_rate)
    if what == "cpp":
        return dist.bootstrap_mean(g.rng, g.passages_counts.astype(float), opts.n_boot)
    if what == "speed":
        return dist.bootstrap_mean(g.rng, g.axial_speeds, opts.n_boot)
    raise ValueError(what)


def _family_block(fits: dict, best: str, boot: np.ndarray, names: tuple) -> dict:
    f = fits[best]
    return {"family": best, "params": f.params,
            "ci95": {n: dist.ci95(boot[:, i]) for i, n in enumerate(names)},
            "aic": f.aic, "ks": f.ks, "loglik": f.loglik,
            "candidates": {k: v.aic for k, v in fits.items() if k != best},
            "candidate_params": {k: v.params for k, v in fits.items()}}


def _tangential(g: Group) -> dict:
    """Summary of the tangential velocity at the impacts, with the best family (no bootstrap)."""
    vt = g.vt[np.isfinite(g.vt)]
    out = {"mean_mps": float(vt.mean()) if vt.size else None,
           "median_mps": float(np.median(vt)) if vt.size else None,
           "std_mps": float(vt.std()) if vt.size else None,
           "median_vt_over_vn": float(np.median(g.vt / g.vn)) if vt.size else None,
           "n_zero": int((vt <= 0).sum())}
    pos = vt[vt > 0]
    if pos.size >= 30:
        fits = dist.fit_candidates(pos)
        best = min(fits, key=lambda f: fits[f].aic)
        out.update({"family": best, "params": fits[best].params, "ks": fits[best].ks})
    return out


def _group_json(g: Group, opts: FitOptions, ratio: dict | None) -> dict:
    best = min(g.imp, key=lambda f: g.imp[f].aic)
    imp = _family_block(g.imp, best, _boot(g, "imp", best, opts), dist.IMPACT_PARAMS[best])
    hi = float(np.quantile(g.vn, 0.995))
    counts, bins = np.histogram(g.vn, bins=40, range=(0.0, hi))
    imp["histogram"] = {"edges_mps": bins.tolist(), "counts": counts.tolist(),
                        "n_above": int((g.vn > hi).sum())}
    imp["quantiles_mps"] = {"p": list(QUANTILE_P), "v": np.quantile(g.vn, QUANTILE_P).tolist()}
    out = {"case": g.case, "u_gas_mps": g.u_gas_mps, "deflection_deg": g.deflection_deg,
           "segment_kind": g.segment_kind, "collision_kind": g.collision_kind,
           "d_lo_m": g.d_lo_m, "d_hi_m": g.d_hi_m, "d_rep_m": g.d_rep_m, "solids_fraction": g.solids_fraction,
           "solids_fraction_local": g.solids_fraction_local,
           "n_samples": g.n, "n_impacts": g.n_impacts, "n_contacts": g.n_contacts,
           "n_censored": g.n_contacts - g.n_impacts,
           "censor_threshold_mps": g.threshold_mps, "censor_threshold_source": g.threshold_source,
           "impact_velocity": imp,
           "tangential_velocity": _tangential(g),
           "rate_per_s": g.rate_per_s, "rate_ci95": dist.ci95(_boot(g, "rate", "", opts)),
           "residence_time_s": g.exposure_s, "n_unmatched_to_passage": g.n_unmatched}
    if g.wait:
        wbest = min(g.wait, key=lambda f: g.wait[f].aic)
        out["waiting_time"] = _family_block(g.wait, wbest, _boot(g, "wait", wbest, opts), dist.WAIT_PARAMS[wbest])
        out["waiting_time"]["n_observed"] = int(g.observed.sum())
        out["waiting_time"]["n_censored"] = int((~g.observed).sum())
    if g.axial_speeds is not None and g.axial_speeds.size:
        out["axial_speed_mps"] = float(g.axial_speeds.mean())
    if g.passages_counts is not None and g.passages_counts.size:
        out["collisions_per_passage"] = float(g.passages_counts.mean())
        out["collisions_per_passage_ci95"] = dist.ci95(_boot(g, "cpp", "", opts))
        out["n_passages"] = int(g.passages_counts.size)
    if g.partner_counts is not None:
        tot = max(sum(g.partner_counts), 1)
        out["partner_size"] = {"class_fractions": [c / tot for c in g.partner_counts],
                               "d_mean_m": g.partner_d_mean_m}
    if ratio is not None:
        out["velocity_ratio"] = ratio["velocity_ratio"]
    return out


# ----------------------------------------------------------------------------- correlations
def _phi_scale(g: Group, phi_ref: float) -> float:
    """Particle-particle rates are proportional to the local solids fraction, that of the group's own
    segments (the case mean would count the concentration in and after bends twice: once in the
    rate, once in the predictor's local alpha_s; formats.md section 3)."""
    if g.collision_kind != "particle":
        return 1.0
    return phi_ref / (g.solids_fraction_local or g.solids_fraction)


def _correlate(groups: list[Group], getter, boots, deflected: bool) -> dict | None:
    u = np.array([g.u_gas_mps for g in groups])
    d = np.array([g.d_rep_m for g in groups])
    th = np.array([g.deflection_deg for g in groups], float) if deflected else None
    y = np.array([getter(g) for g in groups], float)
    w = np.array([g.n for g in groups], float)
    return fit_power_law(u, d, th, y, w, np.array(boots) if boots is not None else None)


def _kind_correlations(groups: list[Group], opts: FitOptions, phi_ref: float) -> dict:
    deflected = groups[0].segment_kind in DEFLECTED_KINDS
    fam = min(dist.IMPACT_FAMILIES, key=lambda f: sum(g.imp[f].aic for g in groups))
    params = {}
    for i, name in enumerate(dist.IMPACT_PARAMS[fam]):
        params[name] = _correlate(groups, lambda g: g.imp[fam].params[name],
                                  [_boot(g, "imp", fam, opts)[:, i] for g in groups], deflected)
    out = {"impact_velocity": {"family": fam, "params": params}}
    r2_key = dist.IMPACT_PARAMS[fam][0]
    out["r2"] = params[r2_key]["r2"]
    out["n_samples"] = int(sum(g.n for g in groups))
    out["rate_per_s"] = _correlate(groups, lambda g: g.rate_per_s * _phi_scale(g, phi_ref),
                                   [_boot(g, "rate", "", opts) * _phi_scale(g, phi_ref) for g in groups], deflected)
    wg = [g for g in groups if g.wait]
    full = [g for g in wg if len(g.wait) == len(dist.WAIT_FAMILIES)]
    wfam = "exponential"
    if full and len(full) == len(wg):
        wfam = min(dist.WAIT_FAMILIES, key=lambda f: sum(g.wait[f].aic for g in wg))
    # a renewal law describes the collisions only if its long-run rate is their count rate: in
    # short, non-stationary passages (particles settling from the feed, bouncing after a bend with
    # a rate that falls along the straight) it is not, and the count rate is used as a Poisson rate
    mismatch = [dist.renewal_rate_per_s(wfam, g.wait[wfam].params) / g.rate_per_s for g in wg
                if wfam in g.wait and g.rate_per_s > 0]
    bad = [m for m in mismatch if not (1.0 - RENEWAL_RATE_TOLERANCE <= m <= 1.0 + RENEWAL_RATE_TOLERANCE)]
    if bad:
        wg = []
        renewal_note = (f"{wfam} waiting times fitted on the passages imply {min(mismatch):.2f}-{max(mismatch):.2f} x "
                        "the count rate (the passages are not stationary): Poisson at the count rate "
                        "(impacts / residence time)")
    if wg:
        wparams = {}
        for i, name in enumerate(dist.WAIT_PARAMS[wfam]):
            def scale(g, name=name):
                s = _phi_scale(g, phi_ref)
                return s if name == "rate_per_s" else (1.0 / s if name == "scale_s" else 1.0)
            wparams[name] = _correlate(wg, lambda g: g.wait[wfam].params[name] * scale(g),
                                       [_boot(g, "wait", wfam, opts)[:, i] * scale(g) for g in wg], deflected)
        out["waiting_time"] = {"family": wfam, "params": wparams}
    else:
        out["waiting_time"] = {"family": "exponential", "params": {"rate_per_s": out["rate_per_s"]},
                               "note": renewal_note if bad
                               else "no passage-resolved waiting times: rate = impacts / residence time"}
    cg = [g for g in groups if g.passages_counts is not None and g.passages_counts.size]
    if cg:
        out["collisions_per_passage"] = _correlate(cg, lambda g: g.passages_counts.mean(),
                                                   [_boot(g, "cpp", "", opts) for g in cg], deflected)
    ag = [g for g in groups if g.axial_speeds is not None and g.axial_speeds.size]
    if ag:
        out["axial_speed_mps"] = _correlate(ag, lambda g: g.axial_speeds.mean(), [_boot(g, "speed", "", opts) for g in ag],
                                            deflected)
    thr = [g.threshold_mps for g in groups]
    out["censor_threshold_mps"] = [min(thr), max(thr)]
    lengths = [x for g in groups for x in g.lengths_m]
    if lengths:
        out["fitted_length_m"] = [min(lengths), max(lengths)]
    return out


def _ratio_correlation(ratios: list[dict]) -> dict | None:
    if not ratios:
        return None
    return fit_power_law(np.array([r["u_gas_mps"] for r in ratios]), np.array([r["d_rep_m"] for r in ratios]),
                         np.array([r["deflection_deg"] for r in ratios]),
                         np.array([r["velocity_ratio"] for r in ratios]),
                         np.array([min(r["n_in"], r["n_out"]) for r in ratios], float),
                         np.array([r["_boot"] for r in ratios]))


def _clean(obj):
    """JSON-safe: numpy scalars to Python, NaN to None, floats to 10 significant digits."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return float(f"{v:.10g}") if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _unique_names(logs: list[CaseLog]) -> None:
    """Cases with the same name get the shortest distinguishing folder suffix: ``rig[s1/run]``."""
    by_name: dict[str, list[CaseLog]] = {}
    for log in logs:
        by_name.setdefault(log.name, []).append(log)
    for name, same in by_name.items():
        if len(same) < 2:
            continue
        parents = [log.path.resolve().parent.parts for log in same]
        for depth in range(1, max(len(p) for p in parents) + 1):
            tags = ["/".join(p[-depth:]) for p in parents]
            if len(set(tags)) == len(tags):
                break
        else:
            tags = [str(i) for i in range(len(same))]
        for log, tag in zip(same, tags):
            log.name = f"{name}[{tag}]"


def _check_paths(paths: list[str | Path]) -> None:
    """At least one log, and none given twice."""
    if not paths:
        raise InputError("<command line>", "LOG", None, "at least one collisions.parquet is required")
    seen: set[Path] = set()
    for p in paths:
        rp = Path(p).resolve()
        if rp in seen:
            raise InputError(str(p), "LOG", str(p), "given twice: every log may be fitted only once")
        seen.add(rp)


def _common_edges(logs: list[CaseLog]) -> np.ndarray:
    """The size-class edges (m) shared by all logs (those of the first; others must agree)."""
    edges = logs[0].edges_m
    for log in logs[1:]:
        if log.edges_m.shape != edges.shape or not np.allclose(log.edges_m, edges, rtol=1e-9, atol=0):
            raise InputError(str(log.path), "metadata.case.layout.solids.psd.edges_m", log.edges_m.tolist(),
                             f"size classes differ from {logs[0].path} ({edges.tolist()}); pass --classes")
    return edges


def _groups_of_logs(logs: list[CaseLog], edges: np.ndarray, opts: FitOptions) -> tuple[list, list, list, list]:
    """Groups, skipped groups, bend velocity ratios and post-bend records of all cases, in the order of the logs."""
    groups, skipped, ratios, post_bend = [], [], [], []
    # with developed-straight laws the cases without bends go first: their straight wall rates are
    # the upstream rates of the bend cases' post-bend excess; the output keeps the order of the logs
    order = list(range(len(logs)))
    developed = None
    if opts.developed_from_m is not None:
        order.sort(key=lambda i: bool(logs[i].deflection_by_segment))
        developed = {}
    per_log = {}
    for i in order:
        log = logs[i]
        per_log[i] = case_groups(log, edges, opts, developed)
        if developed is not None and not log.deflection_by_segment:
            for g in per_log[i][0]:
                if g.segment_kind == "straight" and g.collision_kind == "wall":
                    developed[(float(log.u_gas_mps), g.cls)] = g
        log.ev = log.res = None  # free memory early
    for i in range(len(logs)):
        g, s, r, pb = per_log.pop(i)
        groups += g
        skipped += s
        ratios += r
        post_bend += pb
    return groups, skipped, ratios, post_bend


def _warn_notes_and_skipped(logs: list[CaseLog], skipped: list[dict], warn) -> None:
    """One warning per note of a log and per skipped group."""
    for log in logs:
        for note in log.notes:
            warn(f"fitting: {log.path}: {note}")
    for s in skipped:
        warn(f"fitting: skipped group {s['case']} {s['segment_kind']} {s['collision_kind']} "
             f"d=[{s['d_lo_m']:g}, {s['d_hi_m']:g}] m: {s['reason']} (n={s['n_samples']})")


def _developed_straight(corr: dict, groups: list[Group], opts: FitOptions, paths, warn) -> None:
    """``developed_from_m`` in the straight laws (which must exist); warns on entry straights of unequal length."""
    if "straight" not in corr:
        raise InputError(", ".join(map(str, paths)), "--developed-from-m", opts.developed_from_m,
                         "leaves no straight segment (a straight that starts at least this far from the "
                         "inlet and does not follow a bend): add a straight case, or lower the value")
    corr["straight"]["developed_from_m"] = float(opts.developed_from_m)
    entry_l = sorted({x for g in groups if g.segment_kind == "entry" for x in g.lengths_m})
    if entry_l and entry_l[-1] > 1.01 * entry_l[0]:
        warn(f"fitting: the entry straights have different lengths ({', '.join(f'{x:g}' for x in entry_l)} m): "
             "their impact rates depend on the length (particles settling from the feed), so the entry laws "
             "mix them; give the bend cases' feed straights the straight cases' entry length")


def _correlations(groups: list[Group], ratios: list[dict], post_bend: list[dict], opts: FitOptions,
                  phi_ref: float, paths, warn) -> dict:
    """Power laws per (segment kind, collision kind), of the bend velocity ratio and of the post-bend law."""
    corr: dict = {}
    for sk in FIT_SEGMENT_KINDS:
        for ck in COLLISION_KINDS:
            gs = [g for g in groups if g.segment_kind == sk and g.collision_kind == ck]
            if gs:
                corr.setdefault(sk, {})[ck] = _kind_correlations(gs, opts, phi_ref)
    vr = _ratio_correlation(ratios)
    if vr is not None:
        corr.setdefault("bend", {})["velocity_ratio"] = vr
    elif any(g.segment_kind == "bend" for g in groups):
        warn("fitting: no bend velocity ratio: too few events in the straights before/after the bends")

    fam = corr.get("straight", {}).get("wall", {}).get("impact_velocity", {}).get("family")
    pbc = _post_bend_correlation(post_bend, fam)
    if pbc is not None and "wall" in corr.get("straight", {}):
        corr["straight"]["post_bend"] = pbc
    if opts.developed_from_m is not None:
        _developed_straight(corr, groups, opts, paths, warn)
    return corr


def _methods(opts: FitOptions, corr: dict) -> dict:
    """The ``methods`` block of the output: how every law was fitted."""
    return {
        "censoring": "contacts with vn < v_c = 3 g t_c(v_c) (Hertz contact duration, self-consistent) are not "
                     "impacts: left out of velocities and rates",
        "impact_velocity": "MLE (loc = 0) of lognormal, weibull, gamma; family of the correlation = least "
                           "total AIC over the groups",
        "waiting_time": "censored MLE on per-passage spells (entry->first, between collisions, last->exit "
                        "censored); rate_per_s = impacts / residence time",
        "velocity_ratio": "mean particle speed (events' vx, vy, vz) in the first 10 D after / last 10 D "
                          "before the bend",
        "post_bend": "straights directly after a bend: wall impacts per complete passage in excess of the "
                     "upstream-straight rate x residence; decay length lambda of exp(-x/lambda) on [0, L] by "
                     "maximum likelihood; impacts_per_passage = N_L / (1 - exp(-L/lambda)) (unbounded straight); "
                     "the straight wall rate and waiting times from the other straights",
        **({"developed_straight": f"straight laws (wall and pp) only from straights that start at least "
                                  f"{opts.developed_from_m:g} m from the inlet and do not follow a bend; the "
                                  "feed straights before give segment kind entry; the post-bend excess over the "
                                  "developed wall rate at the same gas velocity and size class"}
           if opts.developed_from_m is not None else {}),
        "particle_particle": "pp contacts counted for both particles; rates scaled to "
                             "reference_solids_fraction linearly",
        **({"post_bend_particle": "pp contacts in the straights right after a bend: segment kind post_bend "
                                  "(deflection of the bend upstream); axial_speed_mps = "
                                  "length / residence per complete passage"} if "post_bend" in corr else {}),
        "bootstrap": f"{opts.n_boot} resamples of the events within each group; power laws refitted "
                     "per resample; 2.5/97.5 percentiles",
    }


def _document(logs: list[CaseLog], edges: np.ndarray, groups: list[Group], skipped: list[dict],
              ratios: list[dict], post_bend: list[dict], corr: dict, phi_ref: float, opts: FitOptions,
              warn) -> dict:
    """The machine-functions document (formats.md section 3) before cleaning: groups, laws, envelope, provenance."""
    ratio_by = {(r["case"], r["deflection_deg"], r["d_lo_m"]): r for r in ratios}
    group_docs = [_group_json(g, opts, ratio_by.get((g.case, g.deflection_deg, g.d_lo_m))
                              if g.segment_kind == "bend" and g.collision_kind == "wall" else None)
                  for g in groups]
    used = sorted({g.cls for g in groups})
    bend_defl = [g.deflection_deg for g in groups if g.segment_kind == "bend"]
    inputs = {}
    for log in logs:
        inputs[f"{log.name}/collisions.parquet"] = log.path
        inputs[f"{log.name}/residence.parquet"] = log.residence_path
    from .envelope import fit_envelope

    envelope = fit_envelope(logs)
    if "unavailable" in envelope:
        warn(f"fitting: no validity envelope: {envelope['unavailable']}")
    return {
        "format_version": format_version_of(corr),
        "kind": "machine_functions",
        "provenance": provenance("fitting", inputs, seed=opts.seed, deterministic=opts.deterministic,
                                 synthetic=any(log.synthetic for log in logs), cases=[log.name for log in logs],
                                 code_version=PROJECT_VERSION, n_bootstrap=opts.n_boot,
                                 min_samples=opts.min_samples),
        "size_classes_m": edges.tolist(),
        "fitted_range": {"u_gas_mps": [min(g.u_gas_mps for g in groups), max(g.u_gas_mps for g in groups)],
                         "d_m": [float(edges[used[0]]), float(edges[used[-1] + 1])],
                         **({"deflection_deg": [min(bend_defl), max(bend_defl)]} if bend_defl else {})},
        "envelope": envelope,
        "reference_solids_fraction": phi_ref,
        "correlations": corr,
        "groups": group_docs,
        "velocity_ratios": ratios,
        "post_bend": post_bend,
        "cases": [log.summary for log in logs],
        "skipped_groups": skipped,
        "methods": _methods(opts, corr),
    }


def fit_logs(paths: list[str | Path], classes_m=None, options: FitOptions | None = None,
             warn=lambda msg: print(msg, file=sys.stderr)) -> dict:
    """Fit machine functions from collision logs; returns the JSON document (formats.md section 3)."""
    opts = options or FitOptions()
    t0 = time.perf_counter()
    _check_paths(paths)
    logs = [read_log(p, None if classes_m is None else np.asarray(classes_m, float)) for p in paths]
    n_events = int(sum(log.ev["t_s"].size for log in logs))            # (the columns are freed as groups are fitted)
    n_passages = int(sum(np.asarray(log.res["t_enter_s"]).size for log in logs))
    edges = _common_edges(logs)
    _unique_names(logs)
    phi_ref = float(np.mean([log.solids_fraction for log in logs]))

    groups, skipped, ratios, post_bend = _groups_of_logs(logs, edges, opts)
    if not groups:
        raise InputError(", ".join(map(str, paths)), "groups", 0,
                         f"no group has at least {opts.min_samples} impacts: nothing to fit")
    # warnings only once the fit is known to succeed (a failure prints one message)
    _warn_notes_and_skipped(logs, skipped, warn)
    for g in groups:
        _fit_group(g, opts)
    corr = _correlations(groups, ratios, post_bend, opts, phi_ref, paths, warn)
    doc = _document(logs, edges, groups, skipped, ratios, post_bend, corr, phi_ref, opts, warn)
    if not opts.deterministic:   # the cost of this fit (left out with --deterministic, like the timestamp)
        doc["cost"] = {"runtime_s": time.perf_counter() - t0,
                       "collision_events": n_events, "passages": n_passages,
                       "bootstrap_resamples": opts.n_boot}
    doc = _clean(doc)
    check_fitted_bounds(doc, paths)
    return doc


def check_fitted_bounds(doc: dict, paths) -> None:
    """The fit must be a file the predictor loads: its laws inside the physical bounds of
    ``predictor.machine_functions`` (docs/formats.md section 3) over the fitted range. A fit outside
    them (logs that pass their own checks but whose statistics are not physical) is refused naming
    the logs and the law, never written."""
    from predictor.machine_functions import parse_machine_functions

    try:
        parse_machine_functions(doc, "<fitted machine functions>")
    except InputError as exc:
        raise InputError(", ".join(map(str, paths)), exc.field, exc.value,
                         f"the fit of these logs is outside the predictor's physical bounds: {exc.allowed}") from None
