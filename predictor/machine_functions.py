"""Machine functions: the collision statistics of a conveying system, fitted from CFD-DEM.

For each segment kind (straight, bend) and collision kind (wall, particle) the file gives
the impact-velocity distribution and the distribution of waiting times between collisions
of one particle, each parameter as a power law in gas velocity, size and deflection; bends
also give wall impacts per passage and the particle velocity ratio out/in; straights after a
bend (format 2) give the post-bend wall impacts N_inf and their decay length; format 5 marks
straight laws fitted on developed straights only (``developed_from_m``). Format:
docs/formats.md section 3 (written by ``fitting fit``).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import special, stats

from .validation import Fields, InputError, check_format_version

# post_bend (format 3): particle-particle laws of the straights right after a bend, with the
# deflection of that bend; the predictor uses them over their fitted length after the bend exit
# entry (format 5): the feed straights of the fitting cases, whose particles have not settled into
# the developed motion; the predictor uses them over the first developed_from_m of a line
SEGMENT_KINDS = ("straight", "bend", "post_bend", "entry")
COLLISION_KINDS = ("wall", "particle")
IMPACT_FAMILIES = {"lognormal": ("median_mps", "sigma_ln"), "weibull": ("scale_mps", "shape"),
                   "gamma": ("shape", "scale_mps")}
WAITING_FAMILIES = {"exponential": ("rate_per_s",), "weibull": ("scale_s", "shape"), "gamma": ("shape", "scale_s")}
D_REF_M = 1e-3
THETA_REF_DEG = 90.0


@dataclass(frozen=True)
class PowerLaw:
    """p = coef (u/1 m/s)^exp_u (d/1 mm)^exp_d (deflection/90 deg)^(exp_theta + exp_theta2 ln(deflection/90 deg))
    (formats.md section 3; exp_theta2 = 0, a plain power law, unless fitted on >= 3 deflections)."""

    coef: float
    exp_u: float = 0.0
    exp_d: float = 0.0
    exp_theta: float = 0.0
    ci95: dict = field(default_factory=dict)
    exp_theta2: float = 0.0

    def deflection_factor(self, deflection_deg) -> np.ndarray:
        """(deflection/90 deg)^(exp_theta + exp_theta2 ln(deflection/90 deg))."""
        th = np.asarray(deflection_deg, dtype=float) / THETA_REF_DEG
        if self.exp_theta2 == 0.0:
            return th ** self.exp_theta
        lt = np.log(th)
        return np.exp(lt * (self.exp_theta + self.exp_theta2 * lt))

    def __call__(self, u_gas_mps, d_m, deflection_deg=THETA_REF_DEG):
        u = np.asarray(u_gas_mps, dtype=float)
        d = np.asarray(d_m, dtype=float)
        return self.coef * u ** self.exp_u * (d / D_REF_M) ** self.exp_d * self.deflection_factor(deflection_deg)

    def bound(self, u_gas_mps, d_m, deflection_deg, which: int) -> np.ndarray:
        """Value with every term at the lower (which=0) or upper (which=1) end of its 95 % interval."""
        c = self.ci95.get("coef", [self.coef, self.coef])[which]
        e = {k: self.ci95.get(k, [getattr(self, k)] * 2)[which] for k in ("exp_u", "exp_d", "exp_theta", "exp_theta2")}
        return PowerLaw(c, **e)(u_gas_mps, d_m, deflection_deg)


@dataclass(frozen=True)
class DistributionLaw:
    family: str
    params: dict  # name -> PowerLaw

    def values(self, u, d, th) -> dict[str, np.ndarray]:
        return {k: np.maximum(p(u, d, th), 1e-300) for k, p in self.params.items()}


@dataclass(frozen=True)
class CollisionLaws:
    impact_velocity: DistributionLaw
    waiting_time: DistributionLaw


@dataclass(frozen=True)
class MachineFunctions:
    size_classes_m: tuple[float, ...]
    fitted_range: dict
    reference_solids_fraction: float
    laws: dict  # (segment_kind, collision_kind) -> CollisionLaws
    collisions_per_passage_law: PowerLaw | None
    velocity_ratio_law: PowerLaw | None
    provenance: dict
    groups: list
    source: str = "<machine functions>"
    post_bend_laws: tuple | None = None  # (impacts_per_passage, decay_length_m) power laws, format 2
    post_bend_fitted_length_m: tuple | None = None  # straight lengths the post-bend law was measured on
    straight_fitted_length_m: tuple | None = None   # lengths of the straights that gave the straight wall rate
    post_bend_particle_fitted_length_m: tuple | None = None  # lengths the post-bend pp laws were measured on
    post_bend_axial_speed_law: PowerLaw | None = None  # mean axial particle speed there (CFD-DEM), format 3
    wall_roughness_deg: float = 0.0  # largest DEM wall roughness of the fitting cases (0: smooth walls)
    # format 5: the straight laws come from developed straights (those starting at least this far
    # from the CFD-DEM inlet); None: from the fitting cases' feed straights
    straight_developed_from_m: float | None = None

    def post_bend_axial_speed_mps(self, d_m, u_gas_mps, deflection_deg) -> np.ndarray | None:
        """Mean axial particle speed over the post_bend length after a bend of this deflection, m/s (CFD-DEM)."""
        if self.post_bend_axial_speed_law is None:
            return None
        return np.asarray(self.post_bend_axial_speed_law(u_gas_mps, d_m, deflection_deg), float)

    def post_bend_particle_length_m(self) -> float | None:
        """Distance from a bend exit over which the post_bend particle-particle laws apply (the longest
        straight they were measured on); None without such laws (format 1-2 files)."""
        if not self.has("post_bend", "particle"):
            return None
        return float(self.post_bend_particle_fitted_length_m[1]) if self.post_bend_particle_fitted_length_m else np.inf

    def entry_length_m(self) -> float | None:
        """Distance from the line inlet over which the entry laws apply (straights before the first
        bend), m; None without entry laws (format 1-4 files)."""
        if self.straight_developed_from_m is None or not self.has("entry", "wall"):
            return None
        return float(self.straight_developed_from_m)

    def post_bend(self, d_m, u_gas_mps, deflection_deg) -> tuple[np.ndarray, np.ndarray] | None:
        """Wall impacts in a straight after a bend of this deflection: (N_inf, lambda_m) of the
        density N_inf exp(-x/lambda)/lambda at distance x from the bend exit (an unbounded
        straight holds N_inf), or None when the file has no post-bend law."""
        if self.post_bend_laws is None:
            return None
        n_law, lam_law = self.post_bend_laws
        return (np.maximum(n_law(u_gas_mps, d_m, deflection_deg), 0.0),
                np.maximum(lam_law(u_gas_mps, d_m, deflection_deg), 1e-6))

    @property
    def synthetic(self) -> bool:
        return bool(self.provenance.get("synthetic", False))

    def has(self, segment_kind: str, collision_kind: str) -> bool:
        return (segment_kind, collision_kind) in self.laws

    def _law(self, segment_kind: str, collision_kind: str) -> CollisionLaws:
        try:
            return self.laws[(segment_kind, collision_kind)]
        except KeyError:
            raise KeyError(f"{self.source}: no machine functions for {segment_kind}/{collision_kind}") from None

    def impact_velocity(self, segment_kind, collision_kind, d_m, u_gas_mps, deflection_deg=THETA_REF_DEG):
        """Frozen scipy.stats distribution of the normal impact velocity, m/s."""
        law = self._law(segment_kind, collision_kind).impact_velocity
        p = law.values(u_gas_mps, d_m, deflection_deg)
        if law.family == "lognormal":
            return stats.lognorm(s=p["sigma_ln"], scale=p["median_mps"])
        if law.family == "weibull":
            return stats.weibull_min(c=p["shape"], scale=p["scale_mps"])
        return stats.gamma(a=p["shape"], scale=p["scale_mps"])

    def sample_impact_velocity(self, rng: np.random.Generator, segment_kind, collision_kind, d_m,
                               u_gas_mps, deflection_deg=THETA_REF_DEG) -> np.ndarray:
        """Draw normal impact velocities, m/s, one per entry of d_m."""
        d = np.asarray(d_m, dtype=float)
        law = self._law(segment_kind, collision_kind).impact_velocity
        p = {k: np.broadcast_to(v, d.shape) for k, v in law.values(u_gas_mps, d, deflection_deg).items()}
        if law.family == "lognormal":
            return p["median_mps"] * np.exp(p["sigma_ln"] * rng.standard_normal(d.shape))
        if law.family == "weibull":
            return p["scale_mps"] * rng.weibull(p["shape"])
        return rng.gamma(p["shape"], p["scale_mps"])

    def waiting_family(self, segment_kind, collision_kind) -> str:
        return self._law(segment_kind, collision_kind).waiting_time.family

    def collision_rate_per_s(self, segment_kind, collision_kind, d_m, u_gas_mps,
                             deflection_deg=THETA_REF_DEG) -> np.ndarray:
        """Mean collision rate of one particle, 1/s (= 1 / mean waiting time)."""
        law = self._law(segment_kind, collision_kind).waiting_time
        p = law.values(u_gas_mps, d_m, deflection_deg)
        if law.family == "exponential":
            return p["rate_per_s"] * np.ones_like(np.asarray(d_m, dtype=float))
        if law.family == "weibull":
            return 1.0 / (p["scale_s"] * special.gamma(1.0 + 1.0 / p["shape"]))
        return 1.0 / (p["shape"] * p["scale_s"])

    def sample_waiting_time(self, rng: np.random.Generator, segment_kind, collision_kind, d_m,
                            u_gas_mps, deflection_deg=THETA_REF_DEG) -> np.ndarray:
        """Draw waiting times between collisions of one particle, s."""
        d = np.asarray(d_m, dtype=float)
        law = self._law(segment_kind, collision_kind).waiting_time
        p = {k: np.broadcast_to(v, d.shape) for k, v in law.values(u_gas_mps, d, deflection_deg).items()}
        if law.family == "exponential":
            return rng.exponential(1.0, d.shape) / p["rate_per_s"]
        if law.family == "weibull":
            return p["scale_s"] * rng.weibull(p["shape"])
        return rng.gamma(p["shape"], p["scale_s"])

    def collisions_per_passage(self, d_m, u_gas_mps, deflection_deg) -> np.ndarray | None:
        """Mean number of wall impacts in one passage of a bend (Poisson mean), or None."""
        if self.collisions_per_passage_law is None:
            return None
        return np.maximum(self.collisions_per_passage_law(u_gas_mps, d_m, deflection_deg), 0.0)

    def velocity_ratio(self, d_m, u_gas_mps, deflection_deg) -> np.ndarray | None:
        """Particle velocity leaving / entering a bend, clipped to (0.01, 1]."""
        if self.velocity_ratio_law is None:
            return None
        return np.clip(self.velocity_ratio_law(u_gas_mps, d_m, deflection_deg), 0.01, 1.0)

    def extrapolation_notes(self, straights_after_bends_m, other_straights_m=()) -> list[str]:
        """Informational notes (not range violations): straights longer than those the straight wall
        rate or the post-bend law was measured on, whose wall rates are extrapolated."""
        notes = []
        after = [float(x) for x in straights_after_bends_m]
        if self.post_bend_laws is not None and self.post_bend_fitted_length_m is not None and after:
            longest, fitted = max(after), float(self.post_bend_fitted_length_m[1])
            if longest > fitted * (1.0 + 1e-9):
                notes.append(f"straights after bends up to {longest:.4g} m long; the post-bend law of {self.source} was "
                             f"measured on straights up to {fitted:.4g} m: its decay is extrapolated beyond that")
        straights = after + [float(x) for x in other_straights_m]
        if self.straight_developed_from_m is not None:
            return notes  # a developed rate holds along any length of straight
        if self.straight_fitted_length_m is not None and straights:
            longest, fitted = max(straights), float(self.straight_fitted_length_m[1])
            if longest > fitted * (1.0 + 1e-9):
                head = (f"straights up to {longest:.4g} m long; the straight wall rate of {self.source} was measured "
                        f"on straights up to {fitted:.4g} m (particles settling from the feed) and is applied "
                        "unchanged along the whole length: ")
                if self.wall_roughness_deg > 0.0:
                    notes.append(head + f"with the cases' wall roughness ({self.wall_roughness_deg:g} deg) the CFD-DEM "
                                 "wall impacts of a long straight settle to a developed rate after about 1 m, which a rate "
                                 "measured on short feed straights underestimates (gangue sweep: 0.7 of it at 20 m/s, a "
                                 "sixth at 35 m/s; bench part straight_development, docs/formats.md section 3)")
                else:
                    notes.append(head + "in longer smooth-walled CFD-DEM straights the bounces die out into sliding "
                                 "contacts, so the developed rate rests on wall roughness and particle shape, which the "
                                 "fitting cases do not model (docs/formats.md section 3)")
        return notes

    def fitted_deflections_deg(self) -> list[float]:
        """The bend deflections of the CFD-DEM cases behind the bend laws (empty for files without groups)."""
        return sorted({float(g["deflection_deg"]) for g in self.groups
                       if isinstance(g, dict) and g.get("segment_kind") == "bend"
                       and isinstance(g.get("deflection_deg"), (int, float))})

    def deflection_notes(self, deflections_deg, tolerance_deg: float = 2.0) -> list[str]:
        """Informational notes (not range violations): bends inside the fitted deflection range but away
        from every fitted deflection, whose laws are interpolated in deflection."""
        fitted = self.fitted_deflections_deg()
        if len(fitted) < 2:
            return []
        between = sorted({float(t) for t in deflections_deg
                          if fitted[0] < t < fitted[-1] and min(abs(t - f) for f in fitted) > tolerance_deg})
        if not between:
            return []
        return [f"bends of {', '.join(f'{t:g}' for t in between)} deg lie between the fitted deflections "
                f"({', '.join(f'{f:g}' for f in fitted)} deg) of {self.source}: their bend and post-bend laws are "
                "interpolated through power laws in deflection, which the CFD-DEM need not follow (gangue sweep, "
                "bench part interpolation: at 60 deg, between 30 and 90 deg, the wall and particle-particle "
                "collisions came out about a third below a CFD-DEM case at 60 deg)"]

    def out_of_range(self, u_gas_mps=None, d_m=None, deflection_deg=None) -> list[str]:
        """Messages for each requested condition outside the fitted range (empty if covered)."""
        msgs = []
        for key, vals, unit in (("u_gas_mps", u_gas_mps, "m/s"), ("d_m", d_m, "m"),
                                ("deflection_deg", deflection_deg, "deg")):
            if vals is None or key not in self.fitted_range:
                continue
            lo, hi = self.fitted_range[key]
            v = np.atleast_1d(np.asarray(vals, dtype=float))
            if v.size == 0:
                continue
            tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
            if v.min() < lo - tol or v.max() > hi + tol:
                msgs.append(f"{key} spans [{v.min():.4g}, {v.max():.4g}] {unit}, outside the fitted range "
                            f"[{lo:.4g}, {hi:.4g}] {unit} of {self.source}")
        return msgs


def _power_law(f: Fields) -> PowerLaw:
    coef = f.number("coef", lo=0.0, lo_open=True)
    exps = [f.number(k, lo=-20.0, hi=20.0, default=0.0) for k in ("exp_u", "exp_d", "exp_theta")]
    theta2 = f.number("exp_theta2", lo=-20.0, hi=20.0, default=0.0)
    ci = f.raw("ci95", default={})
    if not isinstance(ci, dict):
        raise f.error("ci95", ci, "must be a table of [low, high] pairs")
    for k, v in ci.items():
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v) and v[0] <= v[1]):
            raise InputError(f.file, f"{f.name('ci95')}.{k}", v, "must be [low, high] with low <= high")
    for k in list(f.table):
        if k not in ("coef", "exp_u", "exp_d", "exp_theta", "exp_theta2", "ci95"):
            f.used.add(k)  # extra diagnostics (r2, n) are allowed inside a correlation
    return PowerLaw(coef, *exps, ci95={k: [float(a), float(b)] for k, (a, b) in ci.items()}, exp_theta2=theta2)


def _distribution(f: Fields, families: dict) -> DistributionLaw:
    family = f.choice("family", tuple(families))
    p = f.sub("params")
    params = {}
    for name in families[family]:
        params[name] = _power_law(p.sub(name))
    p.reject_unknown()
    for k in list(f.table):
        f.used.add(k)  # diagnostics such as aic, ks, r2
    return DistributionLaw(family, params)


# fields of a collision law (correlations.<segment kind>.<wall|particle>) that `fitting fit` writes for
# the reader (fit quality, sample size, censoring, the per-second rate behind the waiting time)
COLLISION_LAW_DIAGNOSTICS = {"r2", "n_samples", "censor_threshold_mps", "rate_per_s"}


def parse_machine_functions(data: dict, source: str = "<machine functions>") -> MachineFunctions:
    f = Fields(data, source)
    check_format_version(f, (1, 2, 3, 4, 5))
    kind = f.string("kind", default="machine_functions")
    if kind != "machine_functions":
        raise f.error("kind", kind, "must be 'machine_functions'")
    prov = f.raw("provenance", default={})
    if not isinstance(prov, dict):
        raise f.error("provenance", prov, "must be a table")
    edges = f.numbers("size_classes_m", lo=1e-8, hi=1.0, min_len=2, unit="m")
    if any(not b > a for a, b in zip(edges, edges[1:])):
        raise f.error("size_classes_m", edges, "must increase (size-class edges in m, smallest first)")
    fr = f.sub("fitted_range")
    fitted = {}
    for key, lo, hi in (("u_gas_mps", 0.0, 400.0), ("d_m", 0.0, 1.0), ("deflection_deg", 0.0, 180.0)):
        if fr.has(key):
            v = fr.numbers(key, lo=lo, hi=hi, min_len=2)
            if len(v) != 2 or v[0] > v[1]:
                raise fr.error(key, v, "must be [low, high] with low <= high")
            fitted[key] = (v[0], v[1])
    fr.reject_unknown()
    if "d_m" in fitted and (fitted["d_m"][0] < edges[0] * (1 - 1e-9) or fitted["d_m"][1] > edges[-1] * (1 + 1e-9)):
        raise fr.error("d_m", list(fitted["d_m"]),
                       f"must lie within the size classes [{edges[0]:g}, {edges[-1]:g}] m (size_classes_m)")
    ref_alpha = f.number("reference_solids_fraction", lo=0.0, hi=0.6, lo_open=True)
    corr = f.sub("correlations")
    laws = {}
    cpp = None
    vr = None
    post_bend = None
    pb_len = None
    lengths = {}
    pb_speed = None
    developed_from = None
    for sk in SEGMENT_KINDS:
        s = corr.sub(sk, required=False)
        if s is None:
            continue
        for ck in COLLISION_KINDS:
            c = s.sub(ck, required=False)
            if c is None:
                continue
            laws[(sk, ck)] = CollisionLaws(_distribution(c.sub("impact_velocity"), IMPACT_FAMILIES),
                                           _distribution(c.sub("waiting_time"), WAITING_FAMILIES))
            if sk == "post_bend" and ck == "particle" and c.has("axial_speed_mps"):
                pb_speed = _power_law(c.sub("axial_speed_mps"))
            if sk != "bend" and c.has("fitted_length_m"):
                lengths[(sk, ck)] = tuple(c.numbers("fitted_length_m", lo=0.0, hi=1e6, min_len=2, unit="m")[:2])
            if sk == "bend" and ck == "wall" and c.has("collisions_per_passage"):
                cpp = _power_law(c.sub("collisions_per_passage"))
            for k in COLLISION_LAW_DIAGNOSTICS & set(c.table):
                c.used.add(k)                    # written by `fitting fit`, read by people, not here
            c.reject_unknown()                   # a misspelled law must not be silently dropped
        if sk == "bend" and s.has("velocity_ratio"):
            vr = _power_law(s.sub("velocity_ratio"))
        if sk == "straight" and s.has("developed_from_m"):
            developed_from = s.number("developed_from_m", lo=0.0, hi=1e4, lo_open=True, unit="m")
        if sk == "straight" and s.has("post_bend"):
            pb = s.sub("post_bend")
            post_bend = (_power_law(pb.sub("impacts_per_passage")), _power_law(pb.sub("decay_length_m")))
            if pb.has("fitted_length_m"):
                pb_len = tuple(pb.numbers("fitted_length_m", lo=0.0, hi=1e4, min_len=2, unit="m")[:2])
            if pb.has("n_records"):
                pb.used.add("n_records")
            pb.reject_unknown()
        s.reject_unknown()
    corr.reject_unknown()
    if not laws:
        raise f.error("correlations", None, "must hold at least one segment kind / collision kind")
    groups = f.raw("groups", default=[])
    cases = f.raw("cases", default=[])
    rough = [c.get("wall_roughness_deg") for c in cases if isinstance(c, dict)] if isinstance(cases, list) else []
    rough = [float(r) for r in rough if isinstance(r, (int, float)) and not isinstance(r, bool) and 0.0 <= r <= 90.0]
    for k in list(f.table):
        f.used.add(k)  # other top-level diagnostics (skipped_groups, notes)
    return MachineFunctions(tuple(edges), fitted, ref_alpha, laws, cpp, vr, prov, groups, source, post_bend, pb_len,
                            lengths.get(("straight", "wall")), lengths.get(("post_bend", "particle")), pb_speed,
                            max(rough, default=0.0), developed_from)


def load_machine_functions(path: str | Path) -> MachineFunctions:
    """Read and validate a machine-function JSON file (docs/formats.md section 3)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(str(path), "<file>", str(path), "file does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(str(path), "<syntax>", str(exc), "must be valid JSON") from None
    except (IsADirectoryError, PermissionError) as exc:
        raise InputError(str(path), "<file>", str(path), f"cannot be read ({exc.__class__.__name__})") from None
    return parse_machine_functions(data, str(path))
