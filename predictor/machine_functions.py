"""Machine functions: the collision statistics of a conveying system, fitted from CFD-DEM.

For each segment kind (straight, bend) and collision kind (wall, particle) the file gives
the impact-velocity distribution and the distribution of waiting times between collisions
of one particle, each parameter as a power law in gas velocity, size and deflection; bends
also give wall impacts per passage and the particle velocity ratio out/in; straights after a
bend (format 2) give the post-bend wall impacts N_inf and their decay length; format 5 marks
straight laws fitted on developed straights only (``developed_from_m``). Format:
docs/formats.md section 3 (written by ``fitting fit``).

Physical bounds (checked on load, over the file's fitted range: its gas velocities, size
classes and deflections, at the corners and inside; a law outside them is an
:class:`InputError` naming the law, the value and where it was reached):

* impact velocities: every distribution has a finite mean and standard deviation, both at most
  ``impact_velocity_ceiling_mps(u)`` = min(3 u_gas, 200 m/s). A particle cannot hit a wall
  faster than it flies, and it flies slower than the gas (drag accelerates it towards the gas
  velocity, the bend's local gas jets reach about 1.5 u_gas); two particles meet at most at the
  sum of their speeds. 200 m/s is the absolute ceiling: conveying lines run at 10-40 m/s, so
  impacts above it belong to shot peening, not to conveying. Shapes (Weibull, gamma) lie in
  [0.1, 100] and ``sigma_ln`` in (0, 3]: outside them the moments are numerically infinite or
  the distribution is a spike the fit cannot have produced.
* collision rates (1 / mean waiting time, any family): at most ``RATE_CEILING_PER_S`` = 1e4 per
  second and particle. Two separate contacts of one particle are at least a flight between
  them apart: at 1e4 /s a particle at conveying speed (<= 40 m/s) would start a new contact
  every 4 mm, less than the diameter of the mm-sized particles these laws are fitted for;
  the largest fitted rate (gangue bends, 35 m/s) is about 530 /s.
* impacts per passage (bend ``collisions_per_passage``; post-bend impacts over the straight
  length they were measured on, N_inf (1 - exp(-L_fit/lambda)), L_fit = ``fitted_length_m[1]``,
  else 1 m): at most ``IMPACTS_PER_PASSAGE_CEILING`` = 200. Contacts are counted at onset
  (sliding along a wall is one contact), so a particle needs a flight across the pipe for each:
  a 180 deg bend of R/D = 20 is pi 20 = 63 diameters long; the fitted values are 1-15.
  N_inf itself at most 1e6 (numerical: Poisson means far from overflow).
* ``post_bend.decay_length_m`` in [1e-3, 1e4] m (fitted: 0.05-0.5 m; a fit of logs without a
  post-bend excess has no decay and gives hundreds of metres, a uniform excess: harmless; 1e4 m
  is longer than any line), ``velocity_ratio`` in [0.01, 1.1] (a bend slows the particles;
  up to 1.1 is the scatter of a fitted ratio of mean speeds, used as 1),
  ``axial_speed_mps`` in (0, 1.5 u_gas] (particles are not faster than the gas core).
* ``reference_solids_fraction`` in [1e-6, 0.6): below 1e-6 (a solids loading ratio of about
  1e-3) a CFD-DEM case has almost no particle-particle contacts to fit, and the predictor's pp
  rates, scaled by alpha_local / alpha_ref, would be multiplied by thousands; 0.6 is random
  close packing.

A layout whose segments need a law the file lacks (a bend without ``correlations.bend.wall``, a
straight without ``correlations.straight.wall`` beyond the entry length) is refused by
:func:`check_covers_layout`, naming the layout's segment.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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

# physical ceilings of the laws (module docstring; docs/formats.md section 3)
IMPACT_VELOCITY_CEILING_FACTOR = 3.0      # x the gas velocity the law is evaluated at
IMPACT_VELOCITY_CEILING_MPS = 200.0       # absolute
RATE_CEILING_PER_S = 1.0e4                # collisions per second and particle
IMPACTS_PER_PASSAGE_CEILING = 200.0
DECAY_LENGTH_RANGE_M = (1e-3, 1e4)
POST_BEND_N_INF_CEILING = 1e6             # numerical: Poisson means stay far from overflow
VELOCITY_RATIO_RANGE = (0.01, 1.1)
AXIAL_SPEED_CEILING_FACTOR = 1.5          # x the gas velocity
SHAPE_RANGE = (0.1, 100.0)                # Weibull and gamma shapes
SIGMA_LN_MAX = 3.0
SOLIDS_FRACTION_RANGE = (1e-6, 0.6)       # reference solids fraction, [lo, hi)
_DEFAULT_U_RANGE_MPS = (10.0, 40.0)       # where a file names no fitted gas velocities


def impact_velocity_ceiling_mps(u_gas_mps):
    """Largest physical mean (and standard deviation) of a normal impact velocity at this gas
    velocity, m/s: min(3 u_gas, 200 m/s) (module docstring)."""
    return np.minimum(IMPACT_VELOCITY_CEILING_FACTOR * np.asarray(u_gas_mps, float), IMPACT_VELOCITY_CEILING_MPS)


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

    def mean(self, u, d, th) -> np.ndarray:
        """Mean of an impact-velocity law: lognormal median exp(sigma^2/2), Weibull scale
        Gamma(1 + 1/k), gamma shape x scale."""
        p = self.values(u, d, th)
        if self.family == "lognormal":
            return p["median_mps"] * np.exp(0.5 * p["sigma_ln"] ** 2)
        if self.family == "weibull":
            from scipy import special

            return p["scale_mps"] * special.gamma(1.0 + 1.0 / p["shape"])
        return p["shape"] * p["scale_mps"]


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
    # what the CFD-DEM cases covered (predictor.envelope); None: the file records none
    envelope: dict | None = None
    # the shape share of the wall roughness: tilt s.d. per unit incidence angle (largest of the cases)
    wall_roughness_relative: float = 0.0
    # format 6: the normal-velocity law of the post-bend excess impacts (particles thrown from the
    # bend, in the straight wall law's family; a DistributionLaw in u, d and the upstream deflection);
    # None: they take the straight's own law
    post_bend_velocity_law: DistributionLaw | None = None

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

    def post_bend_velocity_params(self, d_m, u_gas_mps, deflection_deg) -> dict | None:
        """Parameters (the straight wall family's names) of the normal-velocity law of the excess
        wall impacts after a bend of this deflection, or None when the file has none (format < 6)."""
        if self.post_bend_velocity_law is None:
            return None
        d = np.asarray(d_m, float)
        return {k: np.broadcast_to(v, d.shape) for k, v in
                self.post_bend_velocity_law.values(u_gas_mps, d, deflection_deg).items()}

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
        from scipy import stats   # here, not at import: scipy.stats costs about 1 s (issue #22)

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
            from scipy import special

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
                if self.wall_roughness_deg > 0.0 and self.wall_roughness_relative > 0.0:
                    notes.append(head + f"with the cases' wall roughness ({self.wall_roughness_deg:g} deg + "
                                 f"{self.wall_roughness_relative:g} x the incidence angle) the developed rate of a long "
                                 "straight was not measured by these cases (docs/formats.md section 3)")
                elif self.wall_roughness_relative > 0.0:
                    notes.append(head + f"with the cases' shape roughness alone ({self.wall_roughness_relative:g} x the "
                                 "incidence angle, no constant part) the CFD-DEM particles of a long straight come to slide "
                                 "on the wall (data/validation/gangue_elbow/README.md, \"Wall roughness\"), so a rate "
                                 "measured on short straights need not hold along this length")
                elif self.wall_roughness_deg > 0.0:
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

    def deflection_notes(self, deflections_deg, tolerance_deg: float = 2.0, bend_model: str = "fitted") -> list[str]:
        """Informational notes (not range violations): bends inside the fitted deflection range but away
        from every fitted deflection, whose laws are interpolated in deflection (with the geometric
        bend model only the bend's particle-particle and post-bend laws are)."""
        fitted = self.fitted_deflections_deg()
        if len(fitted) < 2:
            return []
        between = sorted({float(t) for t in deflections_deg
                          if fitted[0] < t < fitted[-1] and min(abs(t - f) for f in fitted) > tolerance_deg})
        if not between:
            return []
        which = ("their bend particle-particle and post-bend laws are (the bend wall impacts come from the "
                 "geometric bend model)" if bend_model == "geometric" else "their bend and post-bend laws are")
        return [f"bends of {', '.join(f'{t:g}' for t in between)} deg lie between the fitted deflections "
                f"({', '.join(f'{f:g}' for f in fitted)} deg) of {self.source}: {which} "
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
        if not (isinstance(v, list) and len(v) == 2
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)
                and v[0] <= v[1]):
            raise InputError(f.file, f"{f.name('ci95')}.{k}", v, "must be [low, high] (finite numbers) with low <= high")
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


def _box(fitted: dict, edges, deflected: bool):
    """Evaluation grid over the fitted range: gas velocity, size and (for bend laws) deflection,
    the corners and points inside (a deflection curvature may peak inside the range)."""
    u_lo, u_hi = fitted.get("u_gas_mps", _DEFAULT_U_RANGE_MPS)
    d_lo, d_hi = fitted.get("d_m", (edges[0], edges[-1]))
    u_lo, d_lo = max(u_lo, 1e-3), max(d_lo, 1e-9)
    u = np.geomspace(u_lo, max(u_hi, u_lo), 3)
    d = np.geomspace(d_lo, max(d_hi, d_lo), 3)
    if deflected:
        t_lo, t_hi = fitted.get("deflection_deg", (THETA_REF_DEG, THETA_REF_DEG))
        th = np.geomspace(max(t_lo, 1e-3), max(t_hi, t_lo, 1e-3), 7)
    else:
        th = np.array([THETA_REF_DEG])
    U, Dm, TH = np.meshgrid(u, d, th, indexing="ij")
    return U.ravel(), Dm.ravel(), TH.ravel()


def _where(box, i) -> str:
    u, d, th = box
    return f"u_gas {u[i]:.4g} m/s, d {d[i] * 1e3:.4g} mm" + (f", deflection {th[i]:.4g} deg" if th[i] != THETA_REF_DEG else "")


def _eval(law: PowerLaw, box) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.asarray(law(box[0], box[1], box[2]), float)


def _check_range(file: str, name: str, values: np.ndarray, lo, hi, box, what: str, unit: str = "",
                 lo_open: bool = False, span: str = "over the fitted range") -> None:
    """Refuse values outside [lo, hi] (arrays of lo/hi allowed) anywhere on the box; the message
    names the law, its worst value and where it was reached."""
    v = np.asarray(values, float)
    lo_a = np.broadcast_to(np.asarray(-np.inf if lo is None else lo, float), v.shape)
    hi_a = np.broadcast_to(np.asarray(np.inf if hi is None else hi, float), v.shape)
    with np.errstate(all="ignore"):
        bad = ~np.isfinite(v) | (v > hi_a) | ((v <= lo_a) if lo_open else (v < lo_a))
    if not np.any(bad):
        return
    with np.errstate(all="ignore"):
        excess = np.where(~np.isfinite(v), np.inf, np.maximum(v / np.where(hi_a > 0, hi_a, 1.0),
                                                              np.where(v > 0, lo_a / np.where(v > 0, v, 1.0), np.inf)))
    i = int(np.argmax(np.where(bad, excess, -np.inf)))
    u = f" {unit}" if unit else ""
    lo_t = "" if lo is None else f"{'>' if lo_open else '>='} {float(lo_a[i]):.4g}{u}"
    hi_t = "" if hi is None else f"<= {float(hi_a[i]):.4g}{u}"
    rng = " and ".join(t for t in (lo_t, hi_t) if t)
    raise InputError(file, name, float(v[i]) if np.isfinite(v[i]) else str(v[i]),
                     f"{what} must be {rng} {span} (reached at {_where(box, i)}; "
                     "physical bounds: docs/formats.md section 3)")


def _check_impact_law(file: str, name: str, law: "DistributionLaw", box,
                      span: str = "over the fitted range") -> None:
    p = {k: _eval(v, box) for k, v in law.params.items()}
    fam = law.family
    with np.errstate(all="ignore"):
        if fam == "lognormal":
            _check_range(file, f"{name}.params.sigma_ln", p["sigma_ln"], 0.0, SIGMA_LN_MAX, box, "sigma_ln",
                         lo_open=True, span=span)
            s2 = p["sigma_ln"] ** 2
            mean = p["median_mps"] * np.exp(s2 / 2.0)
            sd = mean * np.sqrt(np.expm1(s2))
        elif fam == "weibull":
            _check_range(file, f"{name}.params.shape", p["shape"], *SHAPE_RANGE, box, "the Weibull shape", span=span)
            k, lam = p["shape"], p["scale_mps"]
            from scipy import special

            g1, g2 = special.gamma(1.0 + 1.0 / k), special.gamma(1.0 + 2.0 / k)
            mean = lam * g1
            sd = lam * np.sqrt(np.maximum(g2 - g1 ** 2, 0.0))
        else:
            _check_range(file, f"{name}.params.shape", p["shape"], *SHAPE_RANGE, box, "the gamma shape", span=span)
            mean = p["shape"] * p["scale_mps"]
            sd = np.sqrt(p["shape"]) * p["scale_mps"]
    ceiling = impact_velocity_ceiling_mps(box[0])
    scale_name = f"{name}.params." + IMPACT_FAMILIES[fam][0 if fam != "gamma" else 1]
    _check_range(file, scale_name, mean, None, ceiling, box,
                 "the mean impact velocity (min(3 u_gas, 200 m/s): particles fly slower than the gas)", "m/s",
                 span=span)
    _check_range(file, scale_name, sd, None, ceiling, box,
                 "the standard deviation of the impact velocity (min(3 u_gas, 200 m/s))", "m/s", span=span)


def _check_waiting_law(file: str, name: str, law: "DistributionLaw", box,
                       span: str = "over the fitted range") -> None:
    p = {k: _eval(v, box) for k, v in law.params.items()}
    fam = law.family
    with np.errstate(all="ignore"):
        if fam == "exponential":
            rate, key = p["rate_per_s"], "rate_per_s"
        elif fam == "weibull":
            from scipy import special

            _check_range(file, f"{name}.params.shape", p["shape"], *SHAPE_RANGE, box, "the Weibull shape", span=span)
            rate, key = 1.0 / (p["scale_s"] * special.gamma(1.0 + 1.0 / p["shape"])), "scale_s"
        else:
            _check_range(file, f"{name}.params.shape", p["shape"], *SHAPE_RANGE, box, "the gamma shape", span=span)
            rate, key = 1.0 / (p["shape"] * p["scale_s"]), "scale_s"
    _check_range(file, f"{name}.params.{key}", rate, 0.0, RATE_CEILING_PER_S, box,
                 "the collision rate (1 / mean waiting time; a new contact needs a flight between two)", "1/s",
                 lo_open=True, span=span)


# fields of a collision law (correlations.<segment kind>.<wall|particle>) that `fitting fit` writes for
# the reader (fit quality, sample size, censoring, the per-second rate behind the waiting time)
COLLISION_LAW_DIAGNOSTICS = {"r2", "n_samples", "censor_threshold_mps", "rate_per_s"}


SUPPORTED_FORMATS = (1, 2, 3, 4, 5, 6)  # format_version of machine-function files (docs/formats.md section 3)


def parse_machine_functions(data: dict, source: str = "<machine functions>") -> MachineFunctions:
    f = Fields(data, source)
    check_format_version(f, SUPPORTED_FORMATS)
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
    ref_alpha = f.number("reference_solids_fraction", lo=SOLIDS_FRACTION_RANGE[0], hi=SOLIDS_FRACTION_RANGE[1],
                         hi_open=True, unit="(solids volume fraction of the fitting cases: below 1e-6 they hold almost "
                         "no particle-particle contacts; 0.6 is random close packing)")
    corr = f.sub("correlations")
    laws = {}
    cpp = None
    vr = None
    post_bend = None
    pb_len = None
    lengths = {}
    pb_speed = None
    pb_vel = None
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
            post_bend, pb_len, pb_vel = _parse_post_bend(s.sub("post_bend"))
        s.reject_unknown()
    corr.reject_unknown()
    if not laws:
        raise f.error("correlations", None, "must hold at least one segment kind / collision kind")
    _check_post_bend_family(source, laws, pb_vel)
    _check_bounds(source, fitted, edges, laws, cpp, vr, post_bend, pb_speed, pb_len, pb_vel=pb_vel)
    groups = f.raw("groups", default=[])
    cases = f.raw("cases", default=[])
    rough = [c.get("wall_roughness_deg") for c in cases if isinstance(c, dict)] if isinstance(cases, list) else []
    rough = [float(r) for r in rough if isinstance(r, (int, float)) and not isinstance(r, bool) and 0.0 <= r <= 90.0]
    rel = [c.get("wall_roughness_relative") for c in cases if isinstance(c, dict)] if isinstance(cases, list) else []
    rel = [float(r) for r in rel if isinstance(r, (int, float)) and not isinstance(r, bool) and 0.0 <= r <= 2.0]
    envelope = _parse_envelope(f)
    for k in list(f.table):
        f.used.add(k)  # other top-level diagnostics (skipped_groups, notes)
    return MachineFunctions(tuple(edges), fitted, ref_alpha, laws, cpp, vr, prov, groups, source, post_bend, pb_len,
                            lengths.get(("straight", "wall")), lengths.get(("post_bend", "particle")), pb_speed,
                            max(rough, default=0.0), developed_from, envelope, max(rel, default=0.0), pb_vel)


def _parse_post_bend(pb: Fields) -> tuple:
    """correlations.straight.post_bend: (N_inf, lambda) power laws, the fitted straight lengths and
    the excess impacts' velocity law (format 6), each None when absent."""
    laws = (_power_law(pb.sub("impacts_per_passage")), _power_law(pb.sub("decay_length_m")))
    length = tuple(pb.numbers("fitted_length_m", lo=0.0, hi=1e4, min_len=2, unit="m")[:2]) \
        if pb.has("fitted_length_m") else None
    if pb.has("n_records"):
        pb.used.add("n_records")
    vel = _distribution(pb.sub("impact_velocity"), IMPACT_FAMILIES) if pb.has("impact_velocity") else None
    pb.reject_unknown()
    return laws, length, vel


def _check_post_bend_family(file: str, laws: dict, pb_vel: DistributionLaw | None) -> None:
    """The excess impacts' law is drawn in the straight wall law's family (the engines share its code)."""
    if pb_vel is None:
        return
    straight = laws.get(("straight", "wall"))
    fam = straight.impact_velocity.family if straight is not None else None
    if pb_vel.family != fam:
        raise InputError(file, "correlations.straight.post_bend.impact_velocity.family", pb_vel.family,
                         f"must be the straight wall law's family ({fam}: correlations.straight.wall.impact_velocity)")


ENVELOPE_RANGES = {"pipe_diameter_m": (1e-3, 2.0), "radius_over_D": (0.5, 1e3), "deflection_deg": (0.0, 180.0),
                   "straight_inclination_deg": (-90.0, 90.0), "gas_density_kgpm3": (1e-3, 1e3),
                   "stokes_number": (0.0, 1e9), "solids_loading_ratio": (0.0, 1e3),
                   "solids_fraction": (0.0, 0.6), "u_gas_mps": (0.0, 400.0), "d_m": (0.0, 1.0)}


def _parse_envelope(f: Fields) -> dict | None:
    """The ``envelope`` table (docs/formats.md section 3): [low, high] per dimension, the bend planes
    and the material; ``{"unavailable": reason}`` or absent: None (the predictor says so)."""
    if not f.has("envelope"):
        return None
    e = f.sub("envelope")
    if e.has("unavailable"):
        e.string("unavailable")
        e.reject_unknown()
        return None
    check_format_version(e, (1,))
    env: dict = {"format_version": 1}
    for key, (lo, hi) in ENVELOPE_RANGES.items():
        if e.has(key):
            v = e.numbers(key, lo=lo, hi=hi, min_len=2)
            if len(v) != 2 or v[0] > v[1]:
                raise e.error(key, v, "must be [low, high] with low <= high")
            env[key] = [v[0], v[1]]
    planes = e.raw("bend_planes", default=[])
    if not isinstance(planes, list) or any(p not in ("horizontal", "up", "down") for p in planes):
        raise e.error("bend_planes", planes, 'a list of "horizontal", "up", "down"')
    env["bend_planes"] = list(planes)
    mat = e.raw("material", default=None)
    if mat is not None and (not isinstance(mat, dict) or not isinstance(mat.get("name"), str)):
        raise e.error("material", mat, "a table with the material's name and contact parameters, or null")
    env["material"] = mat
    e.reject_unknown()
    return env


def _check_bounds(file, fitted, edges, laws, cpp, vr, post_bend, pb_speed, pb_len=None,
                  span: str = "over the fitted range", pb_vel=None) -> None:
    """Physical bounds of every law over the fitted range (module docstring), or over ``fitted``-like
    conditions of use (``span`` says which)."""
    boxes = {False: _box(fitted, edges, False), True: _box(fitted, edges, True)}
    for (sk, ck), cl in laws.items():
        box = boxes[sk in ("bend", "post_bend")]
        _check_impact_law(file, f"correlations.{sk}.{ck}.impact_velocity", cl.impact_velocity, box, span)
        _check_waiting_law(file, f"correlations.{sk}.{ck}.waiting_time", cl.waiting_time, box, span)
    bend_box, box = boxes[True], boxes[False]
    if cpp is not None:
        _check_range(file, "correlations.bend.wall.collisions_per_passage", _eval(cpp, bend_box), 0.0,
                     IMPACTS_PER_PASSAGE_CEILING, bend_box,
                     "wall impacts per bend passage (each needs a flight across the pipe)", span=span)
    if vr is not None:
        _check_range(file, "correlations.bend.velocity_ratio", _eval(vr, bend_box), *VELOCITY_RATIO_RANGE, bend_box,
                     "the particle velocity ratio out/in of a bend", span=span)
    if post_bend is not None:
        n_inf, lam = _eval(post_bend[0], bend_box), _eval(post_bend[1], bend_box)
        _check_range(file, "correlations.straight.post_bend.decay_length_m", lam,
                     *DECAY_LENGTH_RANGE_M, bend_box, "the post-bend decay length", "m", span=span)
        _check_range(file, "correlations.straight.post_bend.impacts_per_passage", n_inf, 0.0,
                     POST_BEND_N_INF_CEILING, bend_box, "the post-bend impacts of an unbounded straight, N_inf,",
                     span=span)
        L_fit = float(pb_len[1]) if pb_len else 1.0
        with np.errstate(all="ignore"):
            n_fit = n_inf * -np.expm1(-L_fit / lam)
        _check_range(file, "correlations.straight.post_bend.impacts_per_passage", n_fit, 0.0,
                     IMPACTS_PER_PASSAGE_CEILING, bend_box,
                     f"the post-bend wall impacts per passage of the fitted straight length ({L_fit:g} m), "
                     "N_inf (1 - exp(-L/lambda)),", span=span)
    if pb_vel is not None:
        _check_impact_law(file, "correlations.straight.post_bend.impact_velocity", pb_vel, bend_box, span)
    if pb_speed is not None:
        _check_range(file, "correlations.post_bend.particle.axial_speed_mps", _eval(pb_speed, bend_box), 0.0,
                     AXIAL_SPEED_CEILING_FACTOR * bend_box[0], bend_box,
                     "the axial particle speed (1.5 u_gas: not faster than the gas core)", "m/s", lo_open=True,
                     span=span)


def check_at_conditions(mf: "MachineFunctions", layout, u_gas_mps) -> None:
    """The physical bounds again at the layout's own conditions: the gas velocities along the line
    (``u_gas_mps``, e.g. the 1D flow's), its size classes and its bend deflections, which may lie
    outside the fitted range. There the power laws extrapolate, and far enough they leave the
    physical range (an exponent of 3 in u_gas at twice the fitted velocity is 8 times the rate): such
    a forecast is refused naming the law and the layout, not only warned about."""
    if not isinstance(getattr(mf, "laws", None), dict):
        return
    u = np.asarray(u_gas_mps, float).ravel()
    if u.size == 0 or not np.all(np.isfinite(u)) or np.any(u <= 0):
        return
    e = layout.solids.psd.edges_m
    defl = [s.deflection_deg for s in layout.segments if getattr(s, "kind", "") == "bend"] or [THETA_REF_DEG]
    cond = {"u_gas_mps": (float(u.min()), float(u.max())), "d_m": (float(e[0]), float(e[-1])),
            "deflection_deg": (float(min(defl)), float(max(defl)))}
    span = (f"at the conditions of {layout.source} (outside the fitted range the power law extrapolates; "
            "there it leaves its physical bound)")
    _check_bounds(mf.source, cond, e, mf.laws, mf.collisions_per_passage_law, mf.velocity_ratio_law,
                  mf.post_bend_laws, mf.post_bend_axial_speed_law, mf.post_bend_fitted_length_m, span,
                  pb_vel=getattr(mf, "post_bend_velocity_law", None))


def check_covers_layout(mf: "MachineFunctions", layout) -> None:
    """Every segment kind the layout uses must have a wall law in the file: a bend without
    ``correlations.bend.wall`` would be impact-free, a straight without ``correlations.straight.wall``
    (beyond the entry length of entry laws) too. Refused naming the layout's segment."""
    if not isinstance(getattr(mf, "laws", None), dict):
        return
    entry = mf.entry_length_m() if hasattr(mf, "entry_length_m") else None
    s = 0.0
    first_bend = True
    for k, seg in enumerate(layout.segments):
        kind = getattr(seg, "kind", "straight")
        if kind == "bend":
            length = seg.radius_m * np.radians(seg.deflection_deg)
            first_bend = False
            need = "bend"
        else:
            length = seg.length_m
            # a straight before the first bend lying wholly inside the entry length uses the entry laws
            need = "entry" if (first_bend and entry is not None and s + length <= entry * (1 + 1e-9)) else "straight"
        if not mf.has(need, "wall"):
            have = ", ".join(sorted({f"{a}.{b}" for a, b in mf.laws})) or "none"
            raise InputError(layout.source, f"segments[{k}].kind", kind,
                             f"the machine functions {mf.source} have no wall law for this segment "
                             f"(correlations.{need}.wall; the file holds {have}): its impacts would be left out. "
                             "Use machine functions fitted with such segments")
        s += length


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
