"""Monte Carlo one-dimensional breakage algorithm (ODBA) of Uzi, Kalman & Levy, as reconstructed.

A representative mass of discrete particles marches along the line through the steady 1D flow
(:mod:`predictor.flow1d`); collision times and impact velocities come from the machine
functions (:mod:`predictor.machine_functions`), and every impact goes through the comminution
model (:mod:`predictor.comminution`). Reconstruction: ``../shared/reference/model_reference.md``
section 1.2 ([S]: the paper's exact steps are not public). The choices made here:

Feed. ``n_particles`` particles from the inlet PSD: the number per class is proportional to
``w_i / <d^3>_i`` (largest-remainder rounding), where ``<d^3>_i`` is the mean of d^3 for sizes
uniform in log d over the class; inside a class the sizes are stratified uniform in log d. Each
particle gets its strength (kalman) or breakability (vogel_peukert) at its own size.

Entities. A tracked entity is a parcel of ``count`` identical particles (1 for feed particles).
A breakage event turns a parcel into one parcel per fragment kind of the t10-tn function
(count = parent count x fragments of that kind) plus the residual fragment; the particles of a
parcel share their path afterwards (perfectly correlated: means are unbiased, the variance
over seeds is somewhat larger than for independent fragments). Kinds with at most
``split_fragments_up_to`` (8) fragments are tracked as single particles instead. Fragments inherit the position
and the cumulative collision counters of the parent, and get a fresh strength/breakability at
their own size (fatigue and accumulated energy are reset). Fragments smaller than
``fines_d_m`` (default: the lowest feed edge when the PSD has its default fines bin, else
``min_fragment_d_m``) go to the fines bucket: they keep their mass and size (and appear in every
downstream PSD) but are not broken again, have no collisions and are not collision partners.
Mass is conserved to machine precision (the residual fragment takes parent minus the rest).

Marching. The line is cut into chunks at every station (segment ends, and the requested
stations). Chunk by chunk, all particles in the chunk are processed in vectorised rounds:
each draws its next event; those whose event lies beyond the chunk end move to the end;
the others collide. Cost is linear in the number of particles and in the line length.

Collision times. Wall and particle collisions are competing risks with separate clocks,
drawn from the waiting-time machine functions at the local superficial gas velocity (straights;
bends use the bend-inlet gas velocity, the condition the bend correlations are fitted at).
Exponential waits are redrawn at every chunk start (memoryless, so exact), and after any event
of that kind. Non-exponential (Weibull, gamma) waits keep the elapsed time since the last
collision of that kind: inside a segment the drawn clock is kept; on entering a new segment
the residual is drawn from the new segment's distribution conditioned on exceeding the
elapsed time. The particle-particle rate is scaled by the local solids volume fraction,
``rate = rate_mf * alpha_s(s) / mf.reference_solids_fraction`` (waiting times divided by that
factor): binary collision rate proportional to the partner number density (formats.md sec. 3).

Time to position. For a ladder of sizes spanning the flow's size classes, a table of residence
time tau(s) = int ds/u_p(d, s) (and its inverse) is built per segment on a uniform grid from
``FlowSolution.particle_velocity``; a particle uses the ladder rung nearest to its size in
log d. Particle velocities below 0.05 m/s are floored there so the pick-up point has a finite
residence time.

Bends. If the machine functions give ``collisions_per_passage``, a particle entering a bend
draws Poisson(mean) wall impacts placed uniformly along the bend (sampled as successive
order statistics, which lets pp collisions interleave); a fragment born inside a bend draws
Poisson(mean x remaining bend fraction). Otherwise wall impacts use the waiting times.

After a bend. With a post-bend law (machine functions format 2), a particle entering a
straight that follows a bend draws Poisson(N_inf (exp(-x0/lam) - exp(-L/lam))) extra wall
impacts, x0 its distance from the bend exit (0 on entry, larger for a fragment born there),
placed as successive order statistics of the density exp(-x/lam) on what is left of the
straight; they compete with the straight's own wall clock, which keeps running. With a velocity
law of their own (format 6: particles thrown from the bend hit harder than the straight's own
impacts) they draw from it at the straight's entry conditions (cache columns 8, 9). With
particle-particle laws for that place (``post_bend``, format 3) the first
``MachineFunctions.post_bend_particle_length_m()`` of such a straight uses them (rate and impact
velocity at the deflection of the bend upstream), the rest the straight's own; the pp clock
starts afresh under the new laws at that point (a chunk end, not a station).

Entry. With entry laws (machine functions format 5: the fitting cases' feed straights, whose
particles have not yet settled into the developed motion) the straights before the first bend
use them (wall and particle-particle) over the first ``MachineFunctions.entry_length_m()`` of the
line, the developed straight laws beyond; both clocks start afresh under the new laws at that
point (a chunk end, not a station), a non-exponential one conditioned on the elapsed time.

Impacts. Normal impact velocities from the machine functions. For a particle-particle impact
a partner diameter is drawn from the particles in the chunk at its start (number-weighted by
parcel count, fines excluded; ``partner_weighting="mass"`` weights by mass instead); only the
focal particle is tested (the partner's own collisions are counted from its side).

Outputs per station: mass per size class on ``psd_edges_m`` (the layout's class edges with a
fines bin from 0 to the lowest edge, unless given), real particle number, tracked entities,
mass-weighted mean cumulative wall / particle collisions per particle lineage, and the
impacts (count-weighted) and their mean velocity since the previous station. At the outlet:
``breakage_rate`` = 1 - mass of never-broken feed particles / feed mass, ``sieve_loss`` = mass
fraction below the lowest feed edge, and the outlet PSD.

Engines. ``engine="numpy"`` processes all particles of a chunk in vectorised rounds (one
collision per particle per round). ``engine="numba"`` runs the same algorithm compiled, one
particle at a time through the chunk until it leaves it or breaks (fragments are then made by
:mod:`predictor.comminution` in Python and marched from their birth point); it is the default
("auto") when numba is importable (predictor.odba_kernel). Every particle there draws from its
own xoshiro256** stream (predictor.rng_streams), so the compiled result is the same bytes for any
number of threads (``threads``: particle blocks side by side). The numpy engine draws from one
numpy Generator: the two agree statistically, not bitwise; the tests run both. Clocks run across
stations (observation points); they start afresh only under new laws. Speed: ``make bench`` measures the
1 km example, the scaling in particles and line length, and the Monte Carlo error, into
``bench/results/predictor.json``, with the synthetic laws (lognormal, exponential) and with the
fitted gangue ones (gamma impact velocities, post-bend law), which cost more per event. Cost is
linear in particles and line length. Seeds are independent runs: ``forecast`` runs them side by
side in threads.

Deterministic: one ``numpy.random.default_rng(seed)`` drives everything in a fixed order.

Code. :func:`run_odba` reads as the algorithm: :func:`_feed`, :func:`_record` at the inlet, then
segment by segment a :class:`_Segment` context (its machine functions ``mf_of[k]`` from
:func:`predictor.bend_laws.segment_machine_functions`, built once per forecast; gas velocity,
laws, placed-impact and post-bend / entry switches) and :func:`_march_segment`, chunk by chunk:
:func:`_start_chunk` (laws in force, clocks, partner pool), the rounds (:func:`_numpy_round`:
next event, :func:`_collide`: impact velocities, partners, next clocks, breakage and
:func:`_make_fragments`; or the compiled :func:`_kernel_rounds`), :func:`_record` at stations;
then :func:`_outlet_target` and :func:`_result`. The run's state (population, fines bucket,
accumulators, station records, counters) is one :class:`_Run`.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .comminution import ComminutionModel, comminution_model, sphere_mass_kg
from .interrupts import check_stop
from .layout import Bend, Layout

# the compiled engine (numba; the same marching per particle, each particle with its own stream)
from .odba_kernel import HAVE_NUMBA, N_ACC, N_CACHE, k_chunk, law_table
from .odba_kernel import MODEL_CODE as _MODEL_CODE
from .odba_kernel import V_CODE as _V_CODE  # noqa: F401 - the law family codes, for tests
from .odba_kernel import W_CODE as _W_CODE  # noqa: F401
from .odba_kernel import _k_consts, _k_impact  # noqa: F401 - scalar physics, tested against comminution
from .rng_streams import run_key, seed_streams

_U_P_FLOOR_MPS = 0.05
_GRID_DS_M = 0.02
_GRID_MIN, _GRID_MAX = 33, 2049
_MAX_ROUNDS = 10_000_000


# --------------------------------------------------------------------------- feed
def feed_sample(rng: np.random.Generator, edges_m, mass_fractions, n_particles: int) -> np.ndarray:
    """Feed diameters: n_i ~ w_i/<d^3>_i (largest remainder), stratified uniform in log d per class."""
    e = np.asarray(edges_m, dtype=float)
    w = np.asarray(mass_fractions, dtype=float)
    a, b = e[:-1], e[1:]
    mean_d3 = (b ** 3 - a ** 3) / (3.0 * np.log(b / a))  # <d^3> for d uniform in log d on [a, b]
    share = w / mean_d3
    share = share / share.sum() * n_particles
    n_i = np.floor(share).astype(np.int64)
    rest = n_particles - int(n_i.sum())
    if rest > 0:
        order = np.argsort(-(share - n_i), kind="stable")
        n_i[order[:rest]] += 1
    parts = []
    for i in range(len(w)):
        if n_i[i] == 0:
            continue
        u = (np.arange(n_i[i]) + rng.random(n_i[i])) / n_i[i]
        parts.append(np.exp(np.log(a[i]) + u * np.log(b[i] / a[i])))
    return np.concatenate(parts) if parts else np.empty(0)


# --------------------------------------------------------------------------- residence-time tables
class ResidenceTable:
    """tau(s) = int_0^s ds'/u_p(d_row, s') per size rung, uniform grid per segment, and its inverse."""

    def __init__(self, flow, s_edges_m: np.ndarray):
        dc = np.asarray(flow.d_class_m, dtype=float)
        if dc.size <= 1:
            rows = dc.copy()
        else:
            rows = np.geomspace(dc.min(), dc.max(), min(32, 4 * (dc.size - 1) + 1))
        self.d_rows = rows
        self.log_rows = np.log(rows)
        self.s0 = s_edges_m[:-1].astype(float)
        self.s1 = s_edges_m[1:].astype(float)
        L = self.s1 - self.s0
        self.npts = np.clip(np.ceil(L / _GRID_DS_M).astype(np.int64) + 1, _GRID_MIN, _GRID_MAX)
        self.off = np.concatenate([[0], np.cumsum(self.npts)[:-1]])
        self.ds = L / (self.npts - 1)
        total = int(self.npts.sum())
        R = rows.size
        self.total = total
        self.F = np.empty((R, total))
        self.Sinv = np.empty((R, total))
        self.U = np.empty(total)  # gas velocity and solids fraction on the same grid (compiled engine)
        self.A = np.empty(total)
        self.T0 = np.empty((R, L.size))
        self.DT = np.empty((R, L.size))
        tau0 = np.zeros(R)
        for k in range(L.size):
            s = np.linspace(self.s0[k], self.s1[k], self.npts[k])
            eps = 1e-9 * L[k]
            s_eval = np.clip(s, self.s0[k] + eps, self.s1[k] - eps)  # inside the segment (jumps at ends)
            tau = np.empty((R, s.size))
            # every rung in one call (the same numbers element by element as one call per rung:
            # issue #22, this was one flow call per rung and segment)
            try:
                up_all = np.asarray(flow.particle_velocity(rows[:, None], s_eval[None, :]), float)
            except (ValueError, TypeError, IndexError):
                up_all = None
            if up_all is None or up_all.shape != (R, s.size):  # a flow that does not broadcast: rung by rung
                up_all = np.array([np.asarray(flow.particle_velocity(np.full(s.size, rows[r]), s_eval), float)
                                   for r in range(R)]).reshape(R, s.size)
            up_all = np.maximum(up_all, _U_P_FLOOR_MPS)
            ds_k = np.diff(s)
            for r in range(R):
                up = up_all[r]
                inc = 0.5 * (1.0 / up[1:] + 1.0 / up[:-1]) * ds_k
                tau[r] = tau0[r] + np.concatenate([[0.0], np.cumsum(inc)])
            sl = slice(self.off[k], self.off[k] + self.npts[k])
            self.F[:, sl] = tau
            self.U[sl] = np.asarray(flow.gas_velocity(s_eval), float)
            self.A[sl] = np.asarray(flow.solids_fraction(s_eval), float)
            for r in range(R):
                tg = np.linspace(tau[r, 0], tau[r, -1], self.npts[k])
                self.Sinv[r, sl] = np.interp(tg, tau[r], s)
                self.T0[r, k] = tau[r, 0]
                self.DT[r, k] = (tau[r, -1] - tau[r, 0]) / (self.npts[k] - 1)
            tau0 = tau[:, -1].copy()
        self.Fflat = self.F.ravel()
        self.Sflat = self.Sinv.ravel()

    def row(self, d_m) -> np.ndarray:
        if self.d_rows.size == 1:
            return np.zeros(np.size(d_m), dtype=np.int64)
        x = (np.log(np.asarray(d_m, float)) - self.log_rows[0]) / (self.log_rows[1] - self.log_rows[0])
        return np.clip(np.rint(x), 0, self.d_rows.size - 1).astype(np.int64)

    def tau(self, row, k: int, s_m) -> np.ndarray:
        """Residence time at s (segment k) for particles on rungs ``row``."""
        x = (np.asarray(s_m, float) - self.s0[k]) / self.ds[k]
        n = self.npts[k]
        i = np.clip(np.floor(x), 0, n - 2).astype(np.int64)
        f = np.clip(x - i, 0.0, 1.0)
        g = row * self.total + self.off[k] + i
        return self.Fflat[g] * (1.0 - f) + self.Fflat[g + 1] * f

    def position(self, row, k: int, t_s) -> np.ndarray:
        """Inverse of :meth:`tau` inside segment k."""
        y = (np.asarray(t_s, float) - self.T0[row, k]) / self.DT[row, k]
        n = self.npts[k]
        i = np.clip(np.floor(y), 0, n - 2).astype(np.int64)
        f = np.clip(y - i, 0.0, 1.0)
        g = row * self.total + self.off[k] + i
        return self.Sflat[g] * (1.0 - f) + self.Sflat[g + 1] * f


_TABLE_CACHE: dict = {}  # id(flow) -> (weakref to the flow, fingerprint, ResidenceTable)
_TABLE_CACHE_MAX = 4  # a 10 km line's table is about 40 MB
TABLE_STATS = {"built": 0, "reused": 0}  # counts of residence_table(): built anew / taken from the cache


def _table_fingerprint(flow, s_edges_m) -> bytes | None:
    """Every input of a ResidenceTable of a predictor.flow1d.FlowSolution (its methods read only
    these arrays), or None for another kind of flow (never cached)."""
    if type(flow).__name__ != "FlowSolution" or type(flow).__module__ != "predictor.flow1d":
        return None
    parts = [np.ascontiguousarray(s_edges_m, dtype=float).tobytes()]
    for name in ("s_m", "d_class_m", "u_p_mps", "u_g_mps", "alpha_s"):
        v = getattr(flow, name, None)
        if not isinstance(v, np.ndarray):
            return None
        parts += [name.encode(), str(v.dtype).encode(), str(v.shape).encode(), np.ascontiguousarray(v).tobytes()]
    return b"|".join(parts)


def residence_table(flow, s_edges_m: np.ndarray) -> ResidenceTable:
    """The ResidenceTable of this flow and segment ends, built once and reused by the next runs on
    the same flow (the seeds of a forecast: issue #22). The table is read only during a run; a flow
    whose arrays changed in place since gets a new one (the fingerprint holds all the inputs)."""
    import weakref

    key = _table_fingerprint(flow, s_edges_m)
    if key is None:
        TABLE_STATS["built"] += 1
        return ResidenceTable(flow, s_edges_m)
    hit = _TABLE_CACHE.get(id(flow))
    if hit is not None and hit[0]() is flow and hit[1] == key:
        TABLE_STATS["reused"] += 1
        return hit[2]
    table = ResidenceTable(flow, s_edges_m)
    TABLE_STATS["built"] += 1
    if len(_TABLE_CACHE) >= _TABLE_CACHE_MAX:
        _TABLE_CACHE.clear()
    fid = id(flow)

    def _drop(ref, fid=fid):  # the flow is gone: so is its table
        entry = _TABLE_CACHE.get(fid)
        if entry is not None and entry[0] is ref:
            _TABLE_CACHE.pop(fid, None)

    try:
        _TABLE_CACHE[fid] = (weakref.ref(flow, _drop), key, table)
    except TypeError:  # pragma: no cover - a flow without weak references: not cached
        pass
    return table


# --------------------------------------------------------------------------- population
_FIELDS_F = ("d", "m", "cnt", "s", "tc", "tb", "tw", "tp", "lw", "lp", "cw", "cp", "lam")
_FIELDS_I = ("row", "wl")
_FIELDS_B = ("alive", "nb")


class _Population:
    """Struct of arrays with amortised growth. ``st`` is the comminution state (n, 2); ``rs`` the
    random stream of each entity (n, 4) for the compiled engine (predictor.rng_streams), seeded
    from ``key`` and its serial number (the order of creation in the run)."""

    def __init__(self, cap: int, key=None):
        cap = max(cap, 16)
        self.n = 0
        self.key = np.uint64(run_key(0) if key is None else key)
        self.serial = 0
        self.rs = np.zeros((cap, 4), dtype=np.uint64)
        for f in _FIELDS_F:
            setattr(self, f, np.zeros(cap))
        for f in _FIELDS_I:
            setattr(self, f, np.zeros(cap, dtype=np.int64))
        for f in _FIELDS_B:
            setattr(self, f, np.zeros(cap, dtype=bool))
        self.st = np.zeros((cap, 2))
        self.cache = np.zeros((cap, N_CACHE))

    def _grow(self, need: int) -> None:
        cap = self.d.size
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for f in _FIELDS_F + _FIELDS_I + _FIELDS_B:
            a = getattr(self, f)
            b = np.zeros(new, dtype=a.dtype)
            b[:self.n] = a[:self.n]
            setattr(self, f, b)
        st = np.zeros((new, 2))
        st[:self.n] = self.st[:self.n]
        self.st = st
        c = np.zeros((new, N_CACHE))
        c[:self.n] = self.cache[:self.n]
        self.cache = c
        r = np.zeros((new, 4), dtype=np.uint64)
        r[:self.n] = self.rs[:self.n]
        self.rs = r

    def add(self, k: int, **vals) -> np.ndarray:
        """Append k entities; returns their indices. Unnamed fields start at 0/False."""
        self._grow(self.n + k)
        idx = np.arange(self.n, self.n + k)
        for name, v in vals.items():
            getattr(self, name)[idx] = v
        seed_streams(self.rs, self.n, k, self.key, self.serial)
        self.serial += k
        self.n += k
        return idx

    def compact(self) -> None:
        keep = np.flatnonzero(self.alive[:self.n])
        if keep.size == self.n:
            return
        for f in _FIELDS_F + _FIELDS_I + _FIELDS_B:
            a = getattr(self, f)
            a[:keep.size] = a[keep]
        self.st[:keep.size] = self.st[keep]
        self.cache[:keep.size] = self.cache[keep]
        self.rs[:keep.size] = self.rs[keep]
        self.n = keep.size


# --------------------------------------------------------------------------- result
@dataclass
class OdbaResult:
    """Per-station and outlet results of one Monte Carlo run (arrays over stations S, PSD bins B)."""

    stations_m: np.ndarray
    station_segment: np.ndarray          # (S,) segment index the station ends (or lies in)
    psd_edges_m: np.ndarray              # (B+1,)
    psd_mass_kg: np.ndarray              # (S, B)
    n_particles: np.ndarray              # (S,) real particle number (parcel counts summed)
    n_entities: np.ndarray               # (S,) tracked entities (parcels)
    collisions_wall_mean: np.ndarray     # (S,) mass-weighted mean cumulative wall collisions per lineage
    collisions_particle_mean: np.ndarray
    impacts_wall: np.ndarray             # (S,) real impacts since the previous station
    impacts_particle: np.ndarray
    mean_impact_velocity_wall_mps: np.ndarray      # (S,) NaN where no impact
    mean_impact_velocity_particle_mps: np.ndarray
    collisions_total: np.ndarray         # (S,) int: simulated collision events since the previous station
    breakage_events: np.ndarray          # (S,) int: simulated breakage events since the previous station
    feed_mass_kg: float
    outlet_mass_kg: float
    never_broken_mass_kg: float
    breakage_rate: float                 # = breakage_rate_lineage (kept under this name for compatibility)
    sieve_loss: float                    # mass fraction of the outlet below the lowest feed edge
    mass_balance_rel_error: float
    n_feed: int
    seed: int
    model: str
    perf: dict = field(default_factory=dict)  # timing: not part of to_dict() (not deterministic)
    never_broken_station_kg: np.ndarray | None = None  # (S,) never-broken feed mass at each station
    before_outlet_target: dict | None = None  # the outlet station's values before the outlet target impact
    # the two breakage-rate definitions (docs/formats.md, summary.json):
    # sieve: the rig's, mass fraction of the feed no longer in the feed size range (below its lowest
    #   edge; a fragment is never larger than its parent), (feed mass - outlet mass >= lowest feed edge)/feed mass;
    # lineage: mass fraction of the feed whose particle broke at least once, 1 - never-broken mass/feed mass.
    breakage_rate_sieve: float = float("nan")
    breakage_rate_lineage: float = float("nan")

    @property
    def psd_mass_fractions(self) -> np.ndarray:
        tot = self.psd_mass_kg.sum(axis=1, keepdims=True)
        return self.psd_mass_kg / np.where(tot > 0, tot, 1.0)

    @property
    def outlet_mass_fractions(self) -> np.ndarray:
        return self.psd_mass_fractions[-1]

    @property
    def collisions_per_feed_particle(self) -> dict:
        """Mass-weighted mean collisions per particle lineage at the outlet (per feed particle without breakage)."""
        return {"wall": float(self.collisions_wall_mean[-1]), "particle": float(self.collisions_particle_mean[-1])}

    def size_labels(self) -> list[str]:
        e = self.psd_edges_m * 1e3
        return [f"{e[i]:.4g}-{e[i + 1]:.4g}" for i in range(len(e) - 1)]

    def stations_frame(self):
        """The station records as a pandas DataFrame (the columns of :meth:`station_columns`)."""
        import pandas as pd

        return pd.DataFrame(self.station_columns())

    def station_columns(self) -> dict:
        """The station records as numpy columns, {name: (S,) array}, in the order of stations.parquet
        (without the flow and centreline columns that ``forecast`` adds); no pandas (issue #22)."""
        cols = {"s_m": self.stations_m, "segment_index": self.station_segment}
        frac = self.psd_mass_fractions
        for j, lab in enumerate(self.size_labels()):
            cols[f"mass_frac_{lab}mm"] = frac[:, j]         # the class edges in mm, in the name
        cols.update({"n_particles": self.n_particles, "n_entities": self.n_entities,
                     "collisions_wall_mean": self.collisions_wall_mean,
                     "collisions_particle_mean": self.collisions_particle_mean,
                     "impacts_wall": self.impacts_wall, "impacts_particle": self.impacts_particle,
                     "mean_impact_velocity_wall_mps": self.mean_impact_velocity_wall_mps,
                     "mean_impact_velocity_particle_mps": self.mean_impact_velocity_particle_mps})
        return cols

    def to_dict(self) -> dict:
        out = {}
        for k, v in self.__dict__.items():
            if k == "perf":
                continue
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        out["outlet_mass_fractions"] = self.outlet_mass_fractions.tolist()
        return out


# --------------------------------------------------------------------------- cached laws
class SegmentLaws:
    """The machine-function laws of one segment with their size and deflection parts cached per
    particle: p = [coef (d/1 mm)^exp_d f(theta)] (u/1 m/s)^exp_u, f = PowerLaw.deflection_factor, sampled exactly as
    :class:`~predictor.machine_functions.MachineFunctions` samples (same draws, same order).
    Columns of the cache: 4 j + (0, 1) impact-velocity parameters, 4 j + (2, 3) waiting-time
    parameters, j = 0 wall, 1 particle; 8 and 9 the velocity parameters of the post-bend excess
    wall impacts (at the straight's entry: :meth:`excess_params`). Falls back to the MachineFunctions methods when the
    object has no ``laws`` table."""

    _V_ORDER = {"lognormal": ("median_mps", "sigma_ln"), "weibull": ("scale_mps", "shape"),
                "gamma": ("shape", "scale_mps")}
    _W_ORDER = {"exponential": ("rate_per_s",), "weibull": ("scale_s", "shape"), "gamma": ("shape", "scale_s")}

    def __init__(self, mf, sk: str, th: float, particle: tuple | None = None):
        """``particle``: (segment kind, deflection) of the particle-particle laws when they are not the
        segment's own (post_bend: the straight right after a bend)."""
        self.mf, self.sk, self.th = mf, sk, th
        self.of = {"wall": (sk, th), "particle": particle or (sk, th)}
        self.fast = hasattr(mf, "laws") and isinstance(getattr(mf, "laws"), dict)
        self.kinds = {}
        if not self.fast:
            return
        for j, ck in enumerate(("wall", "particle")):
            sk, th = self.of[ck]
            if not mf.has(sk, ck):
                continue
            cl = mf.laws[(sk, ck)]
            vf, wf = cl.impact_velocity.family, cl.waiting_time.family
            v = [cl.impact_velocity.params[n] for n in self._V_ORDER[vf]]
            w = [cl.waiting_time.params[n] for n in self._W_ORDER[wf]]
            terms = lambda laws: [(p.coef * float(p.deflection_factor(th)), p.exp_d, p.exp_u) for p in laws]  # noqa: E731
            self.kinds[ck] = (j, vf, terms(v), wf, terms(w))

    def base(self, d_m) -> np.ndarray:
        d = np.asarray(d_m, float) / 1e-3
        out = np.ones((d.size, N_CACHE))
        # d ** ed once per distinct exponent, none for ed 0 (d ** 0 is 1 exactly, so coef * 1 is coef):
        # the same numbers with fewer pow over the population at every segment entry (issue #22)
        powers = {}

        def term(coef, ed):
            if ed == 0.0:
                return coef
            p = powers.get(ed)
            if p is None:
                p = powers[ed] = d ** ed
            return coef * p

        for j, _vf, vt, _wf, wt in self.kinds.values():
            for c, (coef, ed, _eu) in enumerate(vt):
                out[:, 4 * j + c] = term(coef, ed)
            for c, (coef, ed, _eu) in enumerate(wt):
                out[:, 4 * j + 2 + c] = term(coef, ed)
        return out

    def excess_params(self, base, d_m, u_gas_mps: float, th_up: float) -> None:
        """Columns 8, 9 of ``base``: the post-bend excess impacts' velocity law (the straight wall
        family's parameters in the order of ``_V_ORDER``) at the straight's entry gas velocity and the
        upstream bend's deflection (machine functions format 6). The excess impacts lie within a few
        decay lengths of the bend exit, where the gas velocity is the entry one."""
        fam = self.kinds["wall"][1]
        p = self.mf.post_bend_velocity_params(d_m, u_gas_mps, th_up)
        for c, name in enumerate(self._V_ORDER[fam]):
            base[:, 8 + c] = np.maximum(p[name], 1e-300)

    def velocity_excess(self, rng, base):
        """Normal velocities of post-bend excess impacts from columns 8, 9 of ``base``."""
        vf = self.kinds["wall"][1]
        p0, p1 = base[:, 8], base[:, 9]
        if vf == "lognormal":
            return p0 * np.exp(p1 * rng.standard_normal(p0.shape))
        if vf == "weibull":
            return p0 * rng.weibull(p1)
        return rng.gamma(p0, p1)

    @staticmethod
    def _param(b, eu, u):
        if eu == 0.0:
            return np.maximum(b, 1e-300)
        return np.maximum(b * (u if eu == 1.0 else u ** eu), 1e-300)

    def velocity(self, rng, ck, d_m, base, u):
        if not self.fast:
            return self.mf.sample_impact_velocity(rng, self.of[ck][0], ck, d_m, u, self.of[ck][1])
        j, vf, vt, _wf, _wt = self.kinds[ck]
        p0 = self._param(base[:, 4 * j], vt[0][2], u)
        p1 = self._param(base[:, 4 * j + 1], vt[1][2], u)
        if vf == "lognormal":
            return p0 * np.exp(p1 * rng.standard_normal(p0.shape))
        if vf == "weibull":
            return p0 * rng.weibull(p1)
        return rng.gamma(p0, p1)

    def wait(self, rng, ck, d_m, base, u):
        if not self.fast:
            return self.mf.sample_waiting_time(rng, self.of[ck][0], ck, d_m, u, self.of[ck][1])
        j, _vf, _vt, wf, wt = self.kinds[ck]
        p0 = self._param(base[:, 4 * j + 2], wt[0][2], u)
        if wf == "exponential":
            return rng.exponential(1.0, p0.shape) / p0
        p1 = self._param(base[:, 4 * j + 3], wt[1][2], u)
        if wf == "weibull":
            return p0 * rng.weibull(p1)
        return rng.gamma(p0, p1)


# --------------------------------------------------------------------------- waiting times
def _waiting_params(mf, sk, ck, d, u, th):
    law = mf._law(sk, ck).waiting_time  # family parameters, for conditional (residual) sampling
    return {k: np.broadcast_to(v, d.shape) for k, v in law.values(u, d, th).items()}


def _residual_wait(rng, mf, sk, ck, d, u, th, elapsed_s, speedup):
    """Residual waiting time given no collision for ``elapsed_s``: T' = T/g with T ~ dist | T > g e."""
    fam = mf.waiting_family(sk, ck)
    g = np.broadcast_to(np.asarray(speedup, float), d.shape)
    if fam == "exponential":
        w = mf.sample_waiting_time(rng, sk, ck, d, u, th)
        return _scale_wait(w, g)
    p = _waiting_params(mf, sk, ck, d, u, th)
    e = np.maximum(np.asarray(elapsed_s, float), 0.0) * g
    uu = 1.0 - rng.random(d.shape)
    if fam == "weibull":
        lam, kk = p["scale_s"], p["shape"]
        T = lam * ((e / lam) ** kk - np.log(uu)) ** (1.0 / kk)
    else:  # gamma
        from scipy import special   # here, not at import (issue #22: the command's import time)

        a, sc = p["shape"], p["scale_s"]
        q = special.gammaincc(a, e / sc)
        with np.errstate(divide="ignore", invalid="ignore"):
            T = sc * special.gammainccinv(a, uu * q)
        bad = ~np.isfinite(T) | (q < 1e-300) | (T < e)
        T = np.where(bad, e + sc * (-np.log(uu)), T)  # far tail: exponential with the scale
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(g > 0, np.maximum(T - e, 0.0) / np.where(g > 0, g, 1.0), np.inf)


def _scale_wait(w, g):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(g > 0, w / np.where(g > 0, g, 1.0), np.inf)


# --------------------------------------------------------------------------- compiled engine
def _comminution_params(model: ComminutionModel) -> tuple[int, np.ndarray]:
    """Model code and parameter vector for :func:`_k_impact` (cp[15]: the strength threshold F_min,ref)."""
    cp = np.zeros(16)
    mat = model.material
    cp[0] = mat.density_kgpm3
    if model.name == "kalman":
        p = model.p
        cp[1], cp[2] = model.E_pw, model.E_pp
        cp[3] = p.equivalence_prefactor
        cp[4], cp[5], cp[6] = p.equivalence_power_a_N, p.equivalence_power_b, p.equivalence_power_k
        cp[7], cp[8], cp[9], cp[10] = p.strength_d_ref_m, p.strength_F50_N, p.strength_size_exponent, p.strength_shape
        cp[11], cp[12] = p.fatigue_coefficient, p.fatigue_exponent
        cp[15] = p.strength_threshold_N
        return (_MODEL_CODE["kalman_hertz"] if p.equivalence == "hertz" else _MODEL_CODE["kalman_power_law"]), cp
    if model.name == "vogel_peukert":
        cp[13], cp[14] = model.p.f_mat_kg_per_Jm, model.p.x_w_min_Jm_per_kg
        return _MODEL_CODE["vogel_peukert"], cp
    return _MODEL_CODE["none"], cp


def _law_codes(laws: SegmentLaws) -> tuple[np.ndarray, np.ndarray]:
    lfam = np.zeros((2, 2), dtype=np.int64)
    leu = np.zeros((2, 4))
    for j, vf, vt, wf, wt in laws.kinds.values():
        lfam[j, 0], lfam[j, 1] = _V_CODE[vf], _W_CODE[wf]
        for c, (_coef, _ed, eu) in enumerate(vt):
            leu[j, c] = eu
        for c, (_coef, _ed, eu) in enumerate(wt):
            leu[j, 2 + c] = eu
    return lfam, leu


# --------------------------------------------------------------------------- per-run state
@dataclass
class _Line:
    """What a run needs of the layout, derived once: segment kinds and deflections, edges, stations."""

    kinds: list
    defl: list
    seg_edges: np.ndarray
    L: float
    tol: float
    stations: np.ndarray
    first_bend: int               # index of the first bend (number of segments without one)
    entry_len: float | None       # the entry laws' length from the inlet (machine functions format 5)
    bend_u: dict                  # bend index -> the gas velocity at its inlet

    @property
    def nseg(self) -> int:
        return len(self.kinds)


@dataclass
class _Stations:
    """Station records (S stations, B PSD bins), filled by :func:`_record`."""

    s_m: np.ndarray
    psd: np.ndarray
    n_part: np.ndarray
    n_ent: np.ndarray
    cw_mean: np.ndarray
    cp_mean: np.ndarray
    imp: np.ndarray               # (S, 2): wall, particle
    vsum: np.ndarray              # (S, 2)
    ev_count: np.ndarray
    br_count: np.ndarray
    seg: np.ndarray
    nb_mass: np.ndarray

    @classmethod
    def empty(cls, stations: np.ndarray, nb_bins: int) -> "_Stations":
        S = stations.size
        return cls(s_m=stations, psd=np.zeros((S, nb_bins)), n_part=np.zeros(S), n_ent=np.zeros(S, dtype=np.int64),
                   cw_mean=np.zeros(S), cp_mean=np.zeros(S), imp=np.zeros((S, 2)), vsum=np.zeros((S, 2)),
                   ev_count=np.zeros(S, dtype=np.int64), br_count=np.zeros(S, dtype=np.int64),
                   seg=np.zeros(S, dtype=np.int64), nb_mass=np.zeros(S))


@dataclass
class _Run:
    """The state of one run: its inputs, the tracked population, the fines bucket (static from
    their birth on, so kept as running sums, not as entities), the accumulators since the last
    station, the station records and the cost counters."""

    rng: np.random.Generator
    seed: int
    model: ComminutionModel
    flow: object
    table: ResidenceTable
    stations: _Stations
    psd_edges: np.ndarray
    feed_edges: np.ndarray
    min_frag: float               # fragments (and feed particles) below this go to the fines bucket
    split_max: int
    breakage: bool
    partner_weighting: str
    alpha_ref: float
    use_kernel: bool
    fines: dict
    k_code: int = 0
    k_cpar: np.ndarray | None = None
    pop: _Population | None = None
    acc: dict = field(default_factory=lambda: {"imp": np.zeros(2), "vsum": np.zeros(2), "ev": 0, "br": 0})
    j_station: int = 1            # the next station to record
    feed_mass: float = 0.0
    n_feed: int = 0
    total_events: int = 0
    total_rounds: int = 0
    kernel_s: float = 0.0
    threads: int = 1              # compiled engine: particle blocks side by side (same numbers for any count)

    @property
    def nb_bins(self) -> int:
        return self.psd_edges.size - 1


@dataclass
class _Segment:
    """One segment's geometry, flow and laws, built once per segment by :func:`_segment`. The laws in
    force (``sk_w`` ... ``laws``) change at the end of the entry length and of the post-bend
    particle-particle length (:func:`_to_developed_laws`)."""

    k: int
    mf: object
    flow: object
    alpha_ref: float
    tol: float
    sk: str
    th: float
    s0: float
    s1: float
    th_up: float | None           # deflection of the bend upstream (a straight right after a bend)
    cpp_law: bool                 # a bend with wall impacts per passage, placed along the arc
    pb_law: bool                  # a straight after a bend with post-bend wall impacts placed from its start
    u_g0: float                   # gas velocity at the segment start
    ub: float | None              # a bend's laws' gas velocity (its inlet's); None: the local one
    s_switch: float | None        # end of the post-bend particle-particle length (a chunk end)
    s_entry_end: float | None     # end of the entry length (a chunk end)
    s_pp_end: float
    pb_speed: bool                # post-bend pp rates scaled by the CFD-DEM / 1D residence times
    bounds: np.ndarray            # chunk ends
    sk_w: str                     # segment kind of the wall laws in force
    has_w: bool
    fam_w: str | None
    sk_p: str                     # (segment kind, deflection) of the particle-particle laws in force
    th_p: float
    has_p: bool
    fam_p: str | None
    laws: SegmentLaws | None = None
    k_lfam: np.ndarray | None = None   # compiled engine: law codes and residence-time rows
    k_leu: np.ndarray | None = None
    k_LT: np.ndarray | None = None     # compiled engine: the law table of the laws in force (odba_kernel.law_table)
    k_T0: np.ndarray | None = None
    k_DT: np.ndarray | None = None
    pb_vel: bool = False               # the post-bend excess impacts have their own velocity law (format 6)

    @property
    def Lk(self) -> float:
        return self.s1 - self.s0

    @property
    def cpp_pos(self) -> bool:
        """Wall impacts placed along the segment (bend, or post-bend straight)."""
        return self.cpp_law or self.pb_law

    @property
    def k_cpp(self) -> int:
        """Compiled engine's code of the placed impacts: 0 none, 1 with the segment's wall law, 2 with
        the post-bend excess impacts' own law (cache columns 8, 9)."""
        return 0 if not self.cpp_pos else (2 if self.pb_vel else 1)

    @property
    def u_pb(self) -> float | None:
        return self.u_g0 if self.pb_law else None

    @property
    def wall_clock(self) -> bool:
        """Wall impacts from the waiting-time clock (not placed per passage)."""
        return self.has_w and not self.cpp_law

    def u_gas(self, s):
        if self.ub is not None:
            return np.full(np.shape(s), self.ub)
        return np.asarray(self.flow.gas_velocity(s), float)

    def speedup(self, s):
        return np.asarray(self.flow.solids_fraction(s), float) / self.alpha_ref

    def set_laws(self, laws: SegmentLaws, use_kernel: bool) -> None:
        self.laws = laws
        if use_kernel:
            self.k_lfam, self.k_leu = _law_codes(laws)
            self.k_LT = None


@dataclass
class _Chunk:
    """One chunk [a, b] of a segment at its start: the particles in it, the partner pool, and which
    clocks the compiled engine draws itself."""

    b: float
    act: np.ndarray
    k_init: bool
    exp_w: bool
    exp_p: bool
    pool_d: np.ndarray
    pool_c: np.ndarray


# --------------------------------------------------------------------------- setup
def default_stations(layout: Layout, spacing_m: float | None = None, centreline=None) -> np.ndarray:
    cl = layout.centreline() if centreline is None else centreline
    L = cl.length_m
    if spacing_m is None:
        spacing_m = max(1.0, L / 100.0)
    return np.union1d(np.arange(0.0, L, spacing_m), cl.s_edges_m)


def _line_of(layout: Layout, flow, mf, stations_m, station_spacing_m) -> _Line:
    cl = layout.centreline()
    seg_edges = cl.s_edges_m
    L = float(seg_edges[-1])
    nseg = len(layout.segments)
    kinds = [g.kind for g in cl.segments]
    tol = 1e-9 * max(L, 1.0)
    if stations_m is None:
        stations = default_stations(layout, station_spacing_m, cl)
    else:
        stations = np.union1d(np.clip(np.asarray(stations_m, float), 0.0, L), seg_edges)
    stations = stations[np.r_[True, np.diff(stations) > tol]]
    stations[-1] = L
    return _Line(kinds=kinds, defl=[s.deflection_deg if isinstance(s, Bend) else 90.0 for s in layout.segments],
                 seg_edges=seg_edges, L=L, tol=tol, stations=stations,
                 first_bend=next((j for j in range(nseg) if kinds[j] == "bend"), nseg),
                 entry_len=mf.entry_length_m() if hasattr(mf, "entry_length_m") else None,
                 bend_u={int(k): float(v) for k, v in getattr(flow, "bend_inlet_u_g_mps", {}).items()})


def _new_run(layout: Layout, flow, mf, material, line: _Line, *, seed, breakage, psd_edges_m, partner_weighting,
             fines_d_m, engine, split_fragments_up_to) -> _Run:
    rng = np.random.default_rng(seed)
    model: ComminutionModel = comminution_model(material)
    min_frag = material.comminution.breakage.min_fragment_d_m
    feed_edges = np.asarray(layout.solids.psd.edges_m, float)
    if psd_edges_m is None:
        psd_edges = np.concatenate([[0.0], feed_edges])
    else:
        psd_edges = np.asarray(psd_edges_m, float)
        if psd_edges[0] > 0.0:
            psd_edges = np.concatenate([[0.0], psd_edges])
    if fines_d_m is None:
        fines_d_m = max(min_frag, float(psd_edges[1])) if psd_edges[0] <= 0.0 else min_frag
    table = residence_table(flow, line.seg_edges)
    if engine not in ("auto", "numpy", "numba"):
        raise ValueError(f"engine must be 'auto', 'numpy' or 'numba', not {engine!r}")
    use_kernel = engine != "numpy" and HAVE_NUMBA and isinstance(getattr(mf, "laws", None), dict)
    if engine == "numba" and not use_kernel:
        raise ValueError("engine='numba' needs numba and MachineFunctions with a laws table")
    nb_bins = psd_edges.size - 1
    run = _Run(rng=rng, seed=int(seed), model=model, flow=flow, table=table, stations=_Stations.empty(line.stations, nb_bins),
               psd_edges=psd_edges, feed_edges=feed_edges, min_frag=max(min_frag, float(fines_d_m)),
               split_max=int(split_fragments_up_to), breakage=breakage, partner_weighting=partner_weighting,
               alpha_ref=float(mf.reference_solids_fraction), use_kernel=use_kernel,
               fines={"psd": np.zeros(nb_bins), "n": 0.0, "ent": 0, "cw": 0.0, "cp": 0.0, "mass": 0.0,
                      "nb": 0.0, "below": 0.0})
    if use_kernel:
        run.k_code, run.k_cpar = _comminution_params(model)
    return run


def _segment(run: _Run, line: _Line, k: int, mf) -> _Segment:
    """The segment's context: its laws (entry, post-bend, developed), gas velocity and chunk ends."""
    sk, th, tol, entry_len = line.kinds[k], line.defl[k], line.tol, line.entry_len
    s0, s1 = float(line.seg_edges[k]), float(line.seg_edges[k + 1])
    # a straight before the first bend, within the entry length of the inlet: entry laws up to
    # s_entry_end, the straight's own beyond (sk_w: segment kind of the wall laws)
    in_entry = entry_len is not None and sk == "straight" and k < line.first_bend and s0 < entry_len - tol
    s_entry_end = entry_len if in_entry and entry_len < s1 - tol else None
    sk_w = "entry" if in_entry else sk
    has_w = mf.has(sk_w, "wall")
    cpp_law = sk == "bend" and has_w and mf.collisions_per_passage(np.array([1e-3]), 20.0, th) is not None
    # straight after a bend: its post-bend wall impacts, placed like the bend's, on top of the rate clock
    th_up = line.defl[k - 1] if k > 0 and line.kinds[k - 1] == "bend" else None
    pb_law = (sk == "straight" and has_w and th_up is not None and hasattr(mf, "post_bend")
              and mf.post_bend(np.array([1e-3]), 20.0, th_up) is not None)
    u_g0 = float(run.flow.gas_velocity(np.array([s0]))[0])
    # ... and its particle-particle laws (format 3) over their fitted length, the straight's beyond
    pp_len = (mf.post_bend_particle_length_m() if sk == "straight" and th_up is not None
              and hasattr(mf, "post_bend_particle_length_m") else None)
    s_switch = s0 + pp_len if pp_len is not None and s0 + pp_len < s1 - tol else None
    sk_p, th_p = ("post_bend", th_up) if pp_len is not None else (sk_w, th)
    # their rates are per second of CFD-DEM residence; the 1D particles cross that stretch faster
    # (no axial loss from the post-bend wall impacts), so the rates are scaled by the ratio of the
    # residence times (CFD-DEM axial speed / 1D), which keeps the impacts per passage
    s_pp_end = min(s_switch if s_switch is not None else s1, s1)
    pb_speed = pp_len is not None and getattr(mf, "post_bend_axial_speed_law", None) is not None
    has_p = mf.has(sk_p, "particle")
    ub = line.bend_u.get(k, None) if sk == "bend" else None
    if sk == "bend" and ub is None:
        ub = u_g0
    stations = line.stations
    bounds = np.concatenate([stations[(stations > s0 + tol) & (stations < s1 - tol)], [s1]])
    if s_switch is not None:  # a chunk end, not a station
        bounds = np.union1d(bounds, [s_switch])
    if s_entry_end is not None:
        bounds = np.union1d(bounds, [s_entry_end])
    seg = _Segment(k=k, mf=mf, flow=run.flow, alpha_ref=run.alpha_ref, tol=tol, sk=sk, th=th, s0=s0, s1=s1,
                   th_up=th_up, cpp_law=cpp_law, pb_law=pb_law, u_g0=u_g0, ub=ub, s_switch=s_switch,
                   s_entry_end=s_entry_end, s_pp_end=s_pp_end, pb_speed=pb_speed, bounds=bounds,
                   sk_w=sk_w, has_w=has_w, fam_w=mf.waiting_family(sk_w, "wall") if has_w else None,
                   sk_p=sk_p, th_p=th_p, has_p=has_p, fam_p=mf.waiting_family(sk_p, "particle") if has_p else None)
    seg.set_laws(SegmentLaws(mf, sk_w, th, particle=(sk_p, th_p)), run.use_kernel)
    seg.pb_vel = bool(pb_law and seg.laws.fast and "wall" in seg.laws.kinds
                      and getattr(mf, "post_bend_velocity_law", None) is not None)
    if run.use_kernel:
        seg.k_T0 = np.ascontiguousarray(run.table.T0[:, k])
        seg.k_DT = np.ascontiguousarray(run.table.DT[:, k])
    return seg


def _to_developed_laws(seg: _Segment, wall: bool, use_kernel: bool) -> None:
    """The straight's own laws from here on: particle-particle, and wall too when ``wall`` (past the
    entry length; past the post-bend pp length only the pp laws change)."""
    mf, sk = seg.mf, seg.sk
    if wall:
        seg.sk_w = sk
        seg.has_w = mf.has(sk, "wall")
        seg.fam_w = mf.waiting_family(sk, "wall") if seg.has_w else None
    seg.sk_p, seg.th_p = sk, seg.th
    seg.has_p = mf.has(sk, "particle")
    seg.fam_p = mf.waiting_family(sk, "particle") if seg.has_p else None
    seg.set_laws(SegmentLaws(mf, sk, seg.th), use_kernel)


# --------------------------------------------------------------------------- feed, fines, record
def _feed(run: _Run, layout: Layout, material, n_particles: int) -> None:
    """The feed particles: fines to the bucket, the rest tracked with their strength at their size."""
    d0 = feed_sample(run.rng, run.feed_edges, layout.solids.psd.mass_fractions, n_particles)
    m0 = sphere_mass_kg(d0, material.density_kgpm3)
    run.n_feed = d0.size
    run.feed_mass = float(np.sum(m0))
    f0 = d0 < run.min_frag
    if f0.any():
        nf = f0.sum()
        _add_fines(run, d0[f0], m0[f0], np.ones(nf), np.zeros(nf), np.zeros(nf), np.ones(nf, bool))
    d0t = d0[~f0]
    run.pop = _Population(4 * d0t.size, key=run_key(run.seed))
    idx = run.pop.add(d0t.size, d=d0t, m=m0[~f0], cnt=1.0, alive=True, nb=True, row=run.table.row(d0t))
    run.pop.st[idx] = run.model.initial_state(run.rng, d0t)


def _add_fines(run: _Run, d, mass, cnt, cw, cp, nb) -> None:
    f, nb_bins = run.fines, run.nb_bins
    b = np.clip(np.searchsorted(run.psd_edges, d, side="right") - 1, 0, nb_bins - 1)
    f["psd"] += np.bincount(b, weights=mass, minlength=nb_bins)
    f["n"] += float(cnt.sum())
    f["ent"] += int(d.size)
    f["cw"] += float((mass * cw).sum())
    f["cp"] += float((mass * cp).sum())
    f["mass"] += float(mass.sum())
    f["nb"] += float(mass[nb].sum())
    f["below"] += float(mass[d < run.feed_edges[0]].sum())


def _record(run: _Run, j: int, seg: int) -> None:
    """Station j (in segment ``seg``): the population's state, and the impacts since the last station."""
    pop, f, rec, acc, nb_bins = run.pop, run.fines, run.stations, run.acc, run.nb_bins
    n = pop.n
    ix = np.flatnonzero(pop.alive[:n])  # the live entities once (the same arrays as boolean masks)
    d, cnt = pop.d[ix], pop.cnt[ix]
    mass = pop.m[ix] * cnt
    b = np.clip(np.searchsorted(run.psd_edges, d, side="right") - 1, 0, nb_bins - 1)
    rec.psd[j] = np.bincount(b, weights=mass, minlength=nb_bins) + f["psd"]
    rec.n_part[j] = cnt.sum() + f["n"]
    rec.n_ent[j] = ix.size + f["ent"]
    tot = mass.sum() + f["mass"]
    rec.cw_mean[j] = ((mass * pop.cw[ix]).sum() + f["cw"]) / tot
    rec.cp_mean[j] = ((mass * pop.cp[ix]).sum() + f["cp"]) / tot
    rec.imp[j], rec.vsum[j] = acc["imp"], acc["vsum"]
    rec.nb_mass[j] = mass[pop.nb[ix]].sum() + f["nb"]
    rec.ev_count[j], rec.br_count[j] = acc["ev"], acc["br"]
    rec.seg[j] = seg
    acc["imp"], acc["vsum"], acc["ev"], acc["br"] = np.zeros(2), np.zeros(2), 0, 0


# --------------------------------------------------------------------------- clocks and placed impacts
def _law_base(run: _Run, seg: _Segment, ix, d) -> np.ndarray:
    """Cached law parameters of entities ix (sizes d), with the post-bend residence correction."""
    b_ = seg.laws.base(d)
    if seg.pb_vel and ix.size:
        seg.laws.excess_params(b_, d, seg.u_g0, seg.th_up)
    if seg.pb_speed and seg.sk_p == "post_bend" and "particle" in seg.laws.kinds and ix.size:
        rows, k, table = run.pop.row[ix], seg.k, run.table
        tau_1d = table.tau(rows, k, np.full(ix.size, seg.s_pp_end)) - table.tau(rows, k, np.full(ix.size, seg.s0))
        v_cfd = np.maximum(seg.mf.post_bend_axial_speed_mps(d, seg.u_g0, seg.th_up), 1e-3)
        c = ((seg.s_pp_end - seg.s0) / v_cfd) / np.maximum(tau_1d, 1e-12)
        fam = seg.laws.kinds["particle"][3]
        if fam == "exponential":
            b_[:, 6] *= c     # rate
        elif fam == "weibull":
            b_[:, 6] /= c     # scale
        else:
            b_[:, 7] /= c     # gamma scale
    return b_


def _draw_wall(run: _Run, seg: _Segment, ix, s_at, elapsed=None) -> np.ndarray:
    """Next wall clock for entities ix at positions s_at (fresh, or residual given elapsed)."""
    pop = run.pop
    d, u = pop.d[ix], seg.u_gas(s_at)
    if elapsed is None:
        w = seg.laws.wait(run.rng, "wall", d, pop.cache[ix], u)
    else:
        w = _residual_wait(run.rng, seg.mf, seg.sk_w, "wall", d, u, seg.th, elapsed, 1.0)
    return pop.tc[ix] + w


def _draw_pp(run: _Run, seg: _Segment, ix, s_at, elapsed=None) -> np.ndarray:
    """Next particle-particle clock (rate scaled by the local solids fraction)."""
    pop = run.pop
    d, u, g = pop.d[ix], seg.u_gas(s_at), seg.speedup(s_at)
    if elapsed is None:
        w = _scale_wait(seg.laws.wait(run.rng, "particle", d, pop.cache[ix], u), g)
    else:
        w = _residual_wait(run.rng, seg.mf, seg.sk_p, "particle", d, u, seg.th_p, elapsed, g)
    return pop.tc[ix] + w


def _place_wall_impacts(run: _Run, seg: _Segment, ix, s_at) -> None:
    """Wall impacts placed along the segment: Poisson(mean x share of the segment ahead)."""
    if not seg.cpp_pos or ix.size == 0:
        return
    pop = run.pop
    if seg.cpp_law:  # bend: uniform along the arc
        mean = np.asarray(seg.mf.collisions_per_passage(pop.d[ix], np.full(ix.size, seg.ub), seg.th), float)
        mean = mean * np.clip((seg.s1 - s_at) / seg.Lk, 0.0, 1.0)
        pop.lam[ix] = np.inf
    else:  # post-bend: N_inf exp(-x/lam)/lam at distance x from the bend exit
        n_inf, lam = seg.mf.post_bend(pop.d[ix], np.full(ix.size, seg.u_pb), seg.th_up)
        x = np.clip(s_at - seg.s0, 0.0, seg.Lk)
        mean = n_inf * (np.exp(-x / lam) - np.exp(-seg.Lk / lam))
        pop.lam[ix] = lam
    pop.wl[ix] = run.rng.poisson(mean)


def _next_placed_wall(run: _Run, seg: _Segment, a, s, row, tw, b):
    """Next of each particle's placed wall impacts (successive order statistics, density ~ exp(-x/lam)
    on [s, s1], uniform for lam inf), if before b and before its rate clock tw: (tw, position, from it)."""
    pop = run.pop
    r = pop.wl[a]
    lam = pop.lam[a]
    uu = 1.0 - run.rng.random(a.size)
    qq = 1.0 - uu ** (1.0 / np.maximum(r, 1))
    sw = s + (seg.s1 - s) * qq
    fin = np.isfinite(lam)
    if fin.any():
        sw[fin] = s[fin] - lam[fin] * np.log1p(qq[fin] * np.expm1(-(seg.s1 - s[fin]) / lam[fin]))
    ok = (r > 0) & (sw < b)
    tcpp = np.where(ok, np.maximum(run.table.tau(row, seg.k, np.where(ok, sw, s)), pop.tc[a]), np.inf)
    from_cpp = ok & (tcpp <= tw)
    return np.where(from_cpp, tcpp, tw), sw, from_cpp


# --------------------------------------------------------------------------- breakage
def _make_fragments(run: _Run, seg: _Segment, par, d_par, s_par, P_par, b: float) -> np.ndarray:
    """Replace broken entities ``par`` by their fragments (born at s_par, in segment ``seg``, chunk
    end b); returns the tracked new ones, with their clocks."""
    pop, table, k = run.pop, run.table, seg.k
    run.acc["br"] += par.size
    fr = run.model.fragments(run.rng, d_par, P_par)
    pe = par[fr.parent_index]
    fd = fr.d_m
    s_f = s_par[fr.parent_index]
    fines = fd < run.min_frag
    m_f = pop.m[pe] * fr.mass_fraction
    c_f = pop.cnt[pe] * fr.multiplicity
    if fines.any():
        _add_fines(run, fd[fines], m_f[fines] * c_f[fines], c_f[fines], pop.cw[pe[fines]], pop.cp[pe[fines]],
                   np.zeros(int(fines.sum()), bool))
    tr = ~fines
    pe, fd, s_f, m_f, c_f = pe[tr], fd[tr], s_f[tr], m_f[tr], c_f[tr]
    if run.split_max > 1:  # few identical fragments: track them one by one (independent fates)
        rep_n = np.where(c_f <= run.split_max, c_f, 1.0).astype(np.int64)
        if np.any(rep_n > 1):
            c_f = np.where(rep_n > 1, 1.0, c_f)
            pe, fd, s_f, m_f, c_f = (np.repeat(x, rep_n) for x in (pe, fd, s_f, m_f, c_f))
    rows_f = table.row(fd)
    tc_f = table.tau(rows_f, k, s_f)
    live = pop.add(fd.size, d=fd, m=m_f, cnt=c_f, s=s_f, tc=tc_f, lw=tc_f, lp=tc_f,
                   cw=pop.cw[pe], cp=pop.cp[pe], row=rows_f, alive=True, nb=False)
    pop.alive[par] = False
    pop.st[live] = run.model.initial_state(run.rng, fd)
    if live.size:
        pop.cache[live] = _law_base(run, seg, live, fd)
        pop.tb[live] = table.tau(pop.row[live], k, np.full(live.size, b))
        _place_wall_impacts(run, seg, live, s_f)
        pop.tw[live] = _draw_wall(run, seg, live, s_f) if seg.wall_clock else np.inf
        pop.tp[live] = _draw_pp(run, seg, live, s_f) if seg.has_p else np.inf
    return live


# --------------------------------------------------------------------------- marching
def _march_segment(run: _Run, seg: _Segment) -> None:
    """March the population through the segment chunk by chunk, recording the stations on the way."""
    rec = run.stations
    a = seg.s0
    for ci, b in enumerate(seg.bounds):
        b = float(b)
        chunk = _start_chunk(run, seg, ci == 0, a, b)
        if run.use_kernel:
            _kernel_rounds(run, seg, chunk)
        else:
            _numpy_rounds(run, seg, chunk)
        if run.j_station < rec.s_m.size and abs(rec.s_m[run.j_station] - b) <= seg.tol:
            _record(run, run.j_station, seg.k)
            run.j_station += 1
        a = b


def _start_chunk(run: _Run, seg: _Segment, first: bool, a: float, b: float) -> _Chunk:
    """Chunk [a, b]: the laws in force from a, the particles moved to a with their clocks, the partner pool."""
    pop = run.pop
    if pop.n > 0 and (pop.n - np.count_nonzero(pop.alive[:pop.n])) > 0.3 * pop.n:
        pop.compact()
    act = np.flatnonzero(pop.alive[:pop.n])
    # past the post-bend particle-particle length: the straight's own pp laws from here on
    switch = seg.s_switch is not None and abs(a - seg.s_switch) <= seg.tol
    # past the entry length: the developed straight laws, wall and pp, from here on
    entry_switch = seg.s_entry_end is not None and abs(a - seg.s_entry_end) <= seg.tol
    if switch or entry_switch:
        _to_developed_laws(seg, entry_switch, run.use_kernel)
    first_p = first or switch or entry_switch  # a pp clock starts under new laws
    first_w = first or entry_switch            # ... and a wall clock
    # fresh exponential clocks only under new laws: the stations are observation points, the
    # clocks run across them (a redraw there would be the same in law, at an RNG draw and a log
    # per particle and station)
    exp_w = first_w and seg.wall_clock and seg.fam_w == "exponential"
    exp_p = first_p and seg.has_p and seg.fam_p == "exponential"
    # the compiled engine sets tc, tb and the exponential clocks itself, unless a
    # non-exponential clock needs its conditional residual at a segment entry
    k_init = run.use_kernel and not ((first_w and seg.wall_clock and not exp_w) or (first_p and seg.has_p and not exp_p))
    if act.size:
        _enter_chunk(run, seg, act, a, b, first, first_p, first_w, clocks=not k_init)
    if seg.has_p and act.size:  # partner pool: particles in the chunk at its start
        wts = pop.cnt[act] if run.partner_weighting == "number" else pop.cnt[act] * pop.m[act]
        pool_d, pool_c = pop.d[act].copy(), np.cumsum(wts)
    else:  # no particle-particle collision in the chunk (the compiled engine wants arrays)
        pool_d, pool_c = np.zeros(1), np.ones(1)
    return _Chunk(b=b, act=act, k_init=k_init, exp_w=exp_w, exp_p=exp_p, pool_d=pool_d, pool_c=pool_c)


def _enter_chunk(run: _Run, seg: _Segment, act, a: float, b: float, first: bool, first_p: bool, first_w: bool,
                 clocks: bool) -> None:
    """Particles ``act`` at the chunk start a: law caches under new laws, placed impacts on entering
    the segment, residence times at a and b and the clocks (unless the compiled engine sets them)."""
    pop, table, k = run.pop, run.table, seg.k
    s_here = np.full(act.size, a)
    pop.s[act] = a
    if first_p:
        pop.cache[act] = _law_base(run, seg, act, pop.d[act])
    if first:
        _place_wall_impacts(run, seg, act, s_here)
    if not seg.wall_clock:
        pop.tw[act] = np.inf
    if not seg.has_p:
        pop.tp[act] = np.inf
    if not clocks:
        return
    pop.tc[act] = table.tau(pop.row[act], k, s_here)
    pop.tb[act] = table.tau(pop.row[act], k, np.full(act.size, b))
    # the clocks keep running inside the segment; under new laws they start afresh (exponential:
    # memoryless) or from their residual given the elapsed time (the other families)
    if seg.wall_clock:
        if first_w:
            pop.tw[act] = _draw_wall(run, seg, act, s_here,
                                     None if seg.fam_w == "exponential" else pop.tc[act] - pop.lw[act])
    else:
        pop.tw[act] = np.inf
    if seg.has_p:
        if first_p:
            pop.tp[act] = _draw_pp(run, seg, act, s_here,
                                   None if seg.fam_p == "exponential" else pop.tc[act] - pop.lp[act])
    else:
        pop.tp[act] = np.inf


def _kernel_rounds(run: _Run, seg: _Segment, chunk: _Chunk) -> None:
    """Compiled engine: each particle through the chunk until it leaves it or breaks; the broken
    ones' fragments (made here) go through the rest of the chunk in the next call."""
    pop, acc = run.pop, run.acc
    pool_c = chunk.pool_c
    pool_guide = np.searchsorted(pool_c, np.arange(pool_c.size) * (pool_c[-1] / pool_c.size),
                                 side="right").astype(np.int64)
    if seg.k_LT is None:   # the laws' gas-velocity factors and the solids-fraction ratio on the grid
        sl = slice(int(run.table.off[seg.k]), int(run.table.off[seg.k] + run.table.npts[seg.k]))
        seg.k_LT = law_table(run.table.U[sl], run.table.A[sl], seg.k_leu, run.alpha_ref, seg.ub)
    a = chunk.act
    do_init = chunk.k_init
    while a.size:
        check_stop()                       # a signal: stop at the next kernel call
        run.total_rounds += 1
        ob = np.zeros(a.size, dtype=bool)
        oP = np.zeros(a.size)
        oacc = np.zeros((a.size, N_ACC))
        t_k = time.perf_counter()
        args = (pop.rs, pop.s, pop.tc, pop.tb, pop.tw, pop.tp, pop.lw, pop.lp, pop.wl, pop.lam, pop.st,
                pop.cw, pop.cp, pop.d, pop.cnt, pop.row, pop.cache, run.table.Fflat, run.table.Sflat,
                run.table.total, int(run.table.off[seg.k]), seg.s0, float(run.table.ds[seg.k]),
                int(run.table.npts[seg.k]), seg.k_T0, seg.k_DT, chunk.b, seg.s1, seg.k_cpp, seg.k_lfam,
                seg.k_LT, chunk.pool_d, pool_c, pool_guide, run.k_code, run.k_cpar, bool(run.breakage))
        _run_blocks(run.threads, a, args, ob, oP, oacc, (do_init, chunk.exp_w, chunk.exp_p))
        do_init = False  # fragments come with their clocks
        run.kernel_s += time.perf_counter() - t_k
        kacc = oacc.sum(axis=0)            # per particle, then summed in one fixed order
        acc["imp"] += kacc[0:2]
        acc["vsum"] += kacc[2:4]
        acc["ev"] += int(kacc[4])
        run.total_events += int(kacc[4])
        ib = np.flatnonzero(ob)
        if ib.size == 0:
            break
        par = a[ib]
        a = _make_fragments(run, seg, par, pop.d[par], pop.s[par].copy(), oP[ib], chunk.b)


_BLOCK_MIN = 2048   # particles per block below which a batch is not split across threads
_POOL = {}          # threads -> ThreadPoolExecutor, shared by the runs of this process


def _run_blocks(threads: int, a, args: tuple, ob, oP, oacc, flags: tuple) -> None:
    """k_chunk on the particles ``a``: in one call, or in ``threads`` contiguous blocks side by side
    (each particle has its own stream and output row, so the numbers do not depend on the split)."""
    n_blk = min(int(threads), a.size // _BLOCK_MIN)
    if n_blk <= 1:
        k_chunk(a, *args, ob, oP, oacc, *flags)
        return
    from concurrent.futures import ThreadPoolExecutor

    pool = _POOL.get(n_blk)
    if pool is None:
        pool = _POOL[n_blk] = ThreadPoolExecutor(n_blk, thread_name_prefix="odba-block")
    cuts = np.linspace(0, a.size, n_blk + 1).astype(np.int64)
    futures = [pool.submit(k_chunk, a[lo:hi], *args, ob[lo:hi], oP[lo:hi], oacc[lo:hi], *flags)
               for lo, hi in zip(cuts[:-1], cuts[1:])]
    for f in futures:
        f.result()


def _numpy_rounds(run: _Run, seg: _Segment, chunk: _Chunk) -> None:
    """Vectorised engine: rounds of one event per particle until every particle left the chunk."""
    a = chunk.act
    rounds = 0
    while a.size:
        check_stop()
        rounds += 1
        run.total_rounds += 1
        if rounds > _MAX_ROUNDS:
            raise RuntimeError("ODBA: too many collision rounds in one chunk")
        a = _numpy_round(run, seg, a, chunk)


def _numpy_round(run: _Run, seg: _Segment, a, chunk: _Chunk) -> np.ndarray:
    """One round: each particle of ``a`` draws its next event (wall or particle-particle clock, or a
    placed wall impact); those whose event lies beyond the chunk end move there, the others collide.
    Returns the particles still in the chunk (fragments included)."""
    pop, b = run.pop, chunk.b
    s = pop.s[a]
    row = pop.row[a]
    tb = pop.tb[a]
    tw = pop.tw[a]  # the rate clock (inf in bends)
    sw = from_cpp = None
    if seg.cpp_pos:
        tw, sw, from_cpp = _next_placed_wall(run, seg, a, s, row, tw, b)
    tp = pop.tp[a]
    te = np.minimum(tw, tp)
    ex = te >= tb
    if ex.any():
        e_ix = a[ex]
        pop.s[e_ix] = b
        pop.tc[e_ix] = tb[ex]
        keep = ~ex
        a, s, row, tw, tp, te = a[keep], s[keep], row[keep], tw[keep], tp[keep], te[keep]
        if seg.cpp_pos:
            sw, from_cpp = sw[keep], from_cpp[keep]
        if a.size == 0:
            return a
    wall = tw <= tp
    if seg.cpp_pos:
        se = np.where(wall & from_cpp, sw, run.table.position(row, seg.k, te))
    else:
        se = run.table.position(row, seg.k, te)
    se = np.clip(se, s, b)
    return _collide(run, seg, a, wall, from_cpp, se, te, chunk)


def _collide(run: _Run, seg: _Segment, a, wall, from_cpp, se, te, chunk: _Chunk) -> np.ndarray:
    """Particles ``a`` collide at positions se, times te (``wall``: with the wall, else with a partner
    from the pool): impact velocities, counters, the next clock of the kind that fired, breakage."""
    pop, rng, acc = run.pop, run.rng, run.acc
    nev = a.size
    run.total_events += nev
    acc["ev"] += nev
    pop.s[a] = se
    pop.tc[a] = te
    d = pop.d[a]
    cnt = pop.cnt[a]
    ug = seg.u_gas(se)
    v = np.empty(nev)
    partner = np.full(nev, np.nan)
    iw = np.flatnonzero(wall)
    ip = np.flatnonzero(~wall)
    if iw.size:
        ex = from_cpp[iw] if seg.pb_vel else np.zeros(iw.size, bool)   # post-bend excess impacts: their own law
        own, ix = iw[~ex], iw[ex]
        v[own] = seg.laws.velocity(rng, "wall", d[own], pop.cache[a[own]], ug[own])
        if ix.size:
            v[ix] = seg.laws.velocity_excess(rng, pop.cache[a[ix]])
    if ip.size:
        v[ip] = seg.laws.velocity(rng, "particle", d[ip], pop.cache[a[ip]], ug[ip])
        pick = np.searchsorted(chunk.pool_c, rng.random(ip.size) * chunk.pool_c[-1], side="right")
        partner[ip] = chunk.pool_d[np.minimum(pick, chunk.pool_d.size - 1)]
    acc["imp"] += (cnt[iw].sum(), cnt[ip].sum())
    acc["vsum"] += ((cnt[iw] * v[iw]).sum(), (cnt[ip] * v[ip]).sum())
    aw, ap = a[iw], a[ip]
    pop.cw[aw] += 1.0
    pop.cp[ap] += 1.0
    # next clocks of the kind that fired
    if iw.size:
        if seg.cpp_pos:
            fc = from_cpp[iw]
            pop.wl[aw[fc]] -= 1
            if not fc.all():
                pop.tw[aw[~fc]] = _draw_wall(run, seg, aw[~fc], se[iw][~fc])
        else:
            pop.tw[aw] = _draw_wall(run, seg, aw, se[iw])
        pop.lw[aw] = te[iw]
    if ip.size:
        pop.tp[ap] = _draw_pp(run, seg, ap, se[ip])
        pop.lp[ap] = te[ip]
    if not run.breakage:
        return a
    broke, st_new, P = run.model.impact(rng, d, pop.st[a], v, partner)
    pop.st[a] = st_new
    if not broke.any():
        return a
    ib = np.flatnonzero(broke)
    live = _make_fragments(run, seg, a[ib], d[ib], se[ib], P[ib], chunk.b)
    return np.concatenate([a[~broke], live])


# --------------------------------------------------------------------------- outlet and result
def _outlet_target(run: _Run, seg: _Segment, ratio: float, L: float) -> dict:
    """Outlet target (cyclone body, silo wall): one wall impact at ``ratio`` x outlet velocity, added
    to the outlet station (recorded again after it); returns that station's values before it."""
    pop, rec = run.pop, run.stations
    before = {"never_broken_mass_kg": float(rec.nb_mass[-1]), "collisions_wall_mean": float(rec.cw_mean[-1]),
              "collisions_particle_mean": float(rec.cp_mean[-1]), "impacts_wall": float(rec.imp[-1, 0]),
              "impact_velocity_sum_wall_mps": float(rec.vsum[-1, 0])}
    a = np.flatnonzero(pop.alive[:pop.n])
    d = pop.d[a]
    v = ratio * run.flow.particle_velocity(d, np.full(d.size, L))
    cnt = pop.cnt[a]
    broke, st_new, P = run.model.impact(run.rng, d, pop.st[a], v, np.full(d.size, np.nan))
    pop.st[a] = st_new
    pop.cw[a] += 1.0
    ib = np.flatnonzero(broke)
    if ib.size:
        _make_fragments(run, seg, a[ib], d[ib], np.full(ib.size, L), P[ib], L)
    rec.imp[-1, 0] += cnt.sum()
    rec.vsum[-1, 0] += (cnt * v).sum()
    rec.ev_count[-1] += a.size
    rec.br_count[-1] += ib.size
    run.total_events += a.size
    keep = rec.imp[-1].copy(), rec.vsum[-1].copy(), rec.ev_count[-1], rec.br_count[-1]
    _record(run, rec.s_m.size - 1, seg.k)  # the outlet station after the target impact
    rec.imp[-1], rec.vsum[-1], rec.ev_count[-1], rec.br_count[-1] = keep
    return before


def _mean_velocity(vsum, imp):
    return np.where(imp > 0, vsum / np.where(imp > 0, imp, 1), np.nan)


def _result(run: _Run, seed: int, t_start: float, before_target: dict | None) -> OdbaResult:
    pop, rec, f, feed_mass = run.pop, run.stations, run.fines, run.feed_mass
    n = pop.n
    al = pop.alive[:n]
    mass_all = (pop.m[:n] * pop.cnt[:n])[al]
    out_mass = float(mass_all.sum()) + f["mass"]
    never = float(mass_all[pop.nb[:n][al]].sum()) + f["nb"]
    below = float(mass_all[pop.d[:n][al] < run.feed_edges[0]].sum()) + f["below"]
    runtime = time.perf_counter() - t_start
    total_events = run.total_events
    return OdbaResult(
        stations_m=rec.s_m, station_segment=rec.seg, psd_edges_m=run.psd_edges, psd_mass_kg=rec.psd,
        n_particles=rec.n_part, n_entities=rec.n_ent, collisions_wall_mean=rec.cw_mean,
        collisions_particle_mean=rec.cp_mean, impacts_wall=rec.imp[:, 0], impacts_particle=rec.imp[:, 1],
        mean_impact_velocity_wall_mps=_mean_velocity(rec.vsum[:, 0], rec.imp[:, 0]),
        mean_impact_velocity_particle_mps=_mean_velocity(rec.vsum[:, 1], rec.imp[:, 1]),
        collisions_total=rec.ev_count, breakage_events=rec.br_count,
        feed_mass_kg=feed_mass, outlet_mass_kg=out_mass, never_broken_mass_kg=never,
        breakage_rate=1.0 - never / feed_mass, sieve_loss=below / out_mass,
        breakage_rate_lineage=1.0 - never / feed_mass, breakage_rate_sieve=below / feed_mass,
        mass_balance_rel_error=(out_mass - feed_mass) / feed_mass, n_feed=int(run.n_feed), seed=int(seed),
        model=run.model.name if run.breakage else "off",
        perf={"runtime_s": runtime, "collision_events": int(total_events),
              "events_per_s": total_events / runtime if runtime > 0 else float("nan"),
              "entities_final": int(al.sum()) + f["ent"], "entities_tracked_final": int(al.sum()),
              "rounds": int(run.total_rounds), "engine": "numba" if run.use_kernel else "numpy",
              "kernel_s": run.kernel_s},
        never_broken_station_kg=rec.nb_mass, before_outlet_target=before_target,
    )


# --------------------------------------------------------------------------- main

def run_odba(layout: Layout, flow, mf, material, *, n_particles: int = 10000, seed: int = 0,
             stations_m=None, station_spacing_m: float | None = None, breakage: bool = True,
             progress: bool = False, psd_edges_m=None, partner_weighting: str = "number",
             fines_d_m: float | None = None, engine: str = "auto",
             split_fragments_up_to: int = 8, bend_model: str = "fitted", threads: int = 1) -> OdbaResult:
    """Run the Monte Carlo ODBA on one line (see the module docstring for the algorithm).

    ``fines_d_m``: fragments smaller than this go to the fines bucket (no further breakage or
    collisions). Default: ``min_fragment_d_m``, raised to the upper edge of the lowest PSD bin
    when that bin starts at 0 (the default fines bin below the feed range): their mass stays in
    that bin whatever happens to them, so their own breakage would change no PSD and neither
    breakage rate, and the cost stays bounded. Pass ``min_fragment_d_m`` to track them and break
    them down to the PSD floor (the fragment function samples sizes down to ``min_fragment_d_m``
    in any case). That is not the default, for two reasons measured with the shipped inputs
    (issue #18; 4000 particles x 20 seeds, resp. 2000 x 5 and 1000 x 3): (1) the cost, collision
    events x2.2 on the demo elbow, x4.2 on the 47 m plant line (x6 run time) and x78 on the 1 km
    line; (2) it changes calibrated results: tracked fines become particle-particle partners
    (number-weighted, ``partner_weighting``), so the coarse particles meet small partners and
    break less, the demo elbow's lineage breakage rate 11.30 +/- 0.11 % -> 10.17 +/- 0.11 %, the
    sieve rate 5.50 +/- 0.07 % -> 4.78 +/- 0.06 % (plant line 14.3 -> 13.6 %, 1 km line within its
    noise). The gangue calibration was made with the default; whether fines should count as
    partners at the machine functions' rates (fitted on feed-size particles) is open.

    ``split_fragments_up_to``: a fragment kind with at most this many identical fragments is
    tracked as that many single particles (each with its own strength and path); larger kinds
    stay parcels. 1 keeps every kind a parcel.

    ``psd_edges_m``: bin edges of the station PSDs; a fines bin from 0 is prepended when the
    first edge is above 0.

    ``engine``: "numpy" (vectorised rounds over particles), "numba" (the same algorithm compiled,
    one particle at a time; needs numba and MachineFunctions laws; it reads the gas velocity and
    solids fraction from the residence-time grid, linear between its points, about 2 cm apart)
    or "auto" (numba when possible). The two engines draw random numbers in
    a different order: each is deterministic, they agree statistically.

    ``bend_model``: "fitted" (the file's bend wall laws, a power law in deflection) or "geometric"
    (each bend's wall laws from its own geometry and entry state: predictor.bend_laws).

    ``threads``: the compiled engine follows large batches of particles in this many blocks side
    by side; every particle has its own random stream, so the result is the same for any count.
    """
    t_start = time.perf_counter()
    from .bend_laws import segment_machine_functions

    line = _line_of(layout, flow, mf, stations_m, station_spacing_m)
    run = _new_run(layout, flow, mf, material, line, seed=seed, breakage=breakage, psd_edges_m=psd_edges_m,
                   partner_weighting=partner_weighting, fines_d_m=fines_d_m, engine=engine,
                   split_fragments_up_to=split_fragments_up_to)
    run.threads = max(1, int(threads))
    _feed(run, layout, material, n_particles)
    _record(run, 0, 0)                                               # the inlet station
    mf_of = segment_machine_functions(mf, layout, flow, bend_model)  # each segment's machine functions
    segments = range(line.nseg)
    if progress:
        from tqdm import tqdm

        segments = tqdm(segments, desc="ODBA segments", unit="seg")
    seg = None
    for k in segments:                     # march segment by segment, chunk by chunk (stations)
        seg = _segment(run, line, k, mf_of[k])
        _march_segment(run, seg)
    ratio_out = float(getattr(getattr(layout, "outlet", None), "impact_velocity_ratio", 0.0))
    before_target = None
    if breakage and ratio_out > 0.0 and run.pop.n > 0:
        before_target = _outlet_target(run, seg, ratio_out, line.L)
    return _result(run, seed, t_start, before_target)


def run_odba_seeds(layout: Layout, flow, mf, material, *, seeds=(0, 1, 2, 3, 4), **kw):
    """Run several seeds; returns (mean, ci95 half-width) dicts over the numeric fields of
    :meth:`OdbaResult.to_dict` (Student-t 95 % interval of the mean)."""
    from scipy import stats

    runs = [run_odba(layout, flow, mf, material, seed=int(sd), **kw).to_dict() for sd in seeds]
    mean, ci = {}, {}
    n = len(runs)
    tq = stats.t.ppf(0.975, n - 1) if n > 1 else float("nan")
    for key, v0 in runs[0].items():
        if isinstance(v0, bool) or key in ("seed", "model"):
            continue
        if isinstance(v0, (int, float, list)):
            try:
                arr = np.array([r[key] for r in runs], dtype=float)
            except (TypeError, ValueError):
                continue
            mean[key] = arr.mean(axis=0)
            ci[key] = tq * arr.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full_like(mean[key], np.nan)
    return mean, ci


# --------------------------------------------------------------------------- cost estimate
# Refuse a forecast whose expected collision events (over all seeds) exceed this, unless the caller
# raises it (`predictor run --max-events`). The Monte Carlo handles 6.7-8.6e6 events/s per core
# (README, `make bench`), so 2e9 events are about 4-5 min of one core: the default 1 km example at
# 10,000 particles and 5 seeds needs 0.5-4e8. A hand-edited or mis-scaled law that asks for more
# would run for hours without a word.
DEFAULT_MAX_EVENTS = 2.0e9


def estimate_collision_events(layout: Layout, flow, mf, n_particles: int, n_seeds: int = 1,
                              bend_model: str = "fitted") -> dict:
    """Expected number of collision events of a forecast, from the laws, before the Monte Carlo.

    Per feed particle (the feed's number shares per size class, four sizes per class uniform in
    log d) and segment, integrated on a grid of the segment: wall rate x residence time
    (residence from the 1D particle velocity, floored at 0.05 m/s as in the Monte Carlo), or the
    bend's ``collisions_per_passage``; the post-bend excess N_inf (1 - exp(-L/lambda)); the
    particle-particle rate x alpha_s / reference_solids_fraction x residence (post_bend laws with
    their CFD-DEM residence correction); the outlet impact. Laws of the same segment kinds and
    places as :func:`run_odba`. Without breakage this is the expected count (the shipped examples:
    within 0.3 % of the Monte Carlo's); with breakage fragments are not followed here: the real
    count was 4-8 % lower on the examples (fines leave the count; tracked fragments add theirs).
    Returns {"events": total over particles and seeds, "per_particle": {"wall", "particle"}}.
    A non-finite estimate is returned as inf."""
    cl = layout.centreline()
    edges = cl.s_edges_m
    nseg = len(layout.segments)
    kinds = [g.kind for g in cl.segments]
    defl = [s.deflection_deg if isinstance(s, Bend) else 90.0 for s in layout.segments]
    e = np.asarray(layout.solids.psd.edges_m, float)
    w = np.asarray(layout.solids.psd.mass_fractions, float)
    a, b = e[:-1], e[1:]
    share = w / ((b ** 3 - a ** 3) / (3.0 * np.log(b / a)))
    share = share / share.sum()
    q = (np.arange(4) + 0.5) / 4.0
    d = np.exp(np.log(a)[:, None] + q[None, :] * np.log(b / a)[:, None]).ravel()   # (4 n_classes,)
    wt = np.repeat(share / 4.0, 4)
    alpha_ref = float(mf.reference_solids_fraction)
    entry_len = mf.entry_length_m() if hasattr(mf, "entry_length_m") else None
    pp_len = mf.post_bend_particle_length_m() if hasattr(mf, "post_bend_particle_length_m") else None
    first_bend = next((j for j in range(nseg) if kinds[j] == "bend"), nseg)
    bend_u = {int(k): float(v) for k, v in getattr(flow, "bend_inlet_u_g_mps", {}).items()}
    wall = np.zeros(d.size)
    pp = np.zeros(d.size)
    from .bend_laws import segment_machine_functions

    mf_of = segment_machine_functions(mf, layout, flow, bend_model)

    def rate(sk, ck, dd, u, th):
        if not mf.has(sk, ck):
            return np.zeros(np.shape(dd))
        return np.asarray(mf.collision_rate_per_s(sk, ck, dd, u, th), float) * np.ones(np.shape(dd))

    with np.errstate(all="ignore"):
        for k in range(nseg):
            mf = mf_of[k]     # the laws of this segment (pipe diameter, bend geometry: run_odba's)
            sk, th = kinds[k], defl[k]
            s0, s1 = float(edges[k]), float(edges[k + 1])
            Lk = s1 - s0
            n = int(np.clip(np.ceil(Lk / 0.05), 8, 200))
            s = s0 + (np.arange(n) + 0.5) * Lk / n                       # midpoints
            ds = Lk / n
            S, Dd = np.meshgrid(s, d, indexing="ij")                       # (n, nd)
            up = np.maximum(np.asarray(flow.particle_velocity(Dd.ravel(), S.ravel()), float), _U_P_FLOOR_MPS)
            dtau = (ds / up).reshape(S.shape)
            u0 = float(np.asarray(flow.gas_velocity(np.array([s0])), float)[0])
            if sk == "bend":
                U = np.full(S.shape, bend_u.get(k, u0))
            else:
                U = np.broadcast_to(np.asarray(flow.gas_velocity(s), float)[:, None], S.shape)
            A = np.broadcast_to(np.asarray(flow.solids_fraction(s), float)[:, None], S.shape) / alpha_ref
            in_entry = (entry_len is not None and sk == "straight" and k < first_bend) & (S < (entry_len or 0.0))
            th_up = defl[k - 1] if k > 0 and kinds[k - 1] == "bend" else None
            # wall
            if sk == "bend" and mf.has("bend", "wall") and mf.collisions_per_passage(d, u0, th) is not None:
                wall += np.asarray(mf.collisions_per_passage(d, np.full(d.size, bend_u.get(k, u0)), th), float)
            else:
                r = np.where(in_entry, rate("entry", "wall", Dd, U, th), rate(sk, "wall", Dd, U, th))
                wall += np.sum(r * dtau, axis=0)
            if sk == "straight" and th_up is not None and mf.has("straight", "wall") and hasattr(mf, "post_bend"):
                pb = mf.post_bend(d, np.full(d.size, u0), th_up)
                if pb is not None:
                    wall += pb[0] * (1.0 - np.exp(-Lk / pb[1]))
            # particle-particle
            r = np.where(in_entry, rate("entry", "particle", Dd, U, th), rate(sk, "particle", Dd, U, th))
            if sk == "straight" and th_up is not None and pp_len is not None:
                near = (S - s0) < pp_len
                r_pb = rate("post_bend", "particle", Dd, U, th_up)
                if getattr(mf, "post_bend_axial_speed_law", None) is not None:
                    s_end = min(s0 + pp_len, s1)
                    tau_1d = np.sum(np.where(near, dtau, 0.0), axis=0)
                    v_cfd = np.maximum(mf.post_bend_axial_speed_mps(d, u0, th_up), 1e-3)
                    r_pb = r_pb * (((s_end - s0) / v_cfd) / np.maximum(tau_1d, 1e-12))[None, :]
                r = np.where(near, r_pb, r)
            pp += np.sum(r * A * dtau, axis=0)
        out_ratio = float(getattr(getattr(layout, "outlet", None), "impact_velocity_ratio", 0.0))
        per_w = float(np.sum(wt * wall)) + (1.0 if out_ratio > 0.0 else 0.0)
        per_p = float(np.sum(wt * pp))
        total = (per_w + per_p) * float(n_particles) * float(n_seeds)
    if not np.isfinite(total):
        total = float("inf")
    return {"events": total, "per_particle": {"wall": per_w, "particle": per_p}}
