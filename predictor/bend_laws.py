"""Bend laws from the bend's geometry: the machine functions of one bend of a layout, built from the
rebound chain of :mod:`predictor.bend_model` instead of the fitted power law in deflection.

The fitted bend laws of a machine-function file come from CFD-DEM bends of one R/D (and a few
deflections) and carry to other bends only through a power law in the deflection; R/D, the pipe
diameter and the particle's own approach speed do not enter. Here the wall impacts of each bend of
the layout come from its own geometry (R/D, deflection, pipe diameter), the particle speed at its
entry from the 1D flow, the transverse motion the particles bring from the straight upstream (from
the file's straight wall rate, :func:`predictor.bend_model.transverse_angle_rms_rad`) and the DEM
contact law the file's CFD-DEM used (its envelope's material: restitution and friction
particle-wall, and the wall roughness of its cases). Nothing is fitted.

The result is a copy of the machine functions in which the bend's wall laws are replaced for that
bend: impacts per passage and the impact-velocity distribution (the file's family, matched to the
chain's mean and variance of the normal impact velocity) as power laws in size over the file's size
classes, at that bend's conditions (exp_u = exp_theta = 0).

The bend's particle-particle laws stay the fitted ones, scaled for a bend of another R/D than the
fitting cases' by the chain's mean normal wall-impact velocity here over the one at the fitted R/D
(same deflection, entry speed, pipe and size): in a bend the particle-particle contacts are between
particles rebounding off the outer wall and the stream, so their relative velocity goes with the
rebound velocity, and the binary collision rate n sigma v_rel with it (kinetic theory: the rate per
particle is the partner number density times the cross-section pi (d_i + d_j)^2 / 4 times the
relative velocity). The impact-velocity law's scale parameter and the rate are multiplied by that
ratio; inside the fitted R/D range it is 1 and the laws are the file's. Everything downstream of
the bend (post-bend laws) stays the fitted one.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np

from .bend_model import WallContact, bend_impact_stats, transverse_angle_rms_rad
from .machine_functions import CollisionLaws, DistributionLaw, MachineFunctions, PowerLaw, D_REF_M

BEND_MODELS = ("fitted", "geometric")


def resolve_bend_model(mf: MachineFunctions, requested: str = "auto") -> str:
    """"auto": geometric when the file records the DEM contact law of its CFD-DEM (envelope.material:
    particle-wall restitution and friction), else fitted (a synthetic or older file); an explicit
    choice stands (geometric on a file without the contact law is refused by :func:`contact_of`)."""
    if requested == "auto":
        m = (mf.envelope or {}).get("material") or {}
        return "geometric" if mf.has("bend", "wall") and {"dem.restitution_pw", "dem.friction_pw"} <= set(m) else "fitted"
    if requested not in BEND_MODELS:
        raise ValueError(f"bend_model must be auto or one of {', '.join(BEND_MODELS)}, not {requested!r}")
    return requested


def contact_of(mf: MachineFunctions) -> tuple[WallContact, dict]:
    """The DEM contact law and the material properties the file's CFD-DEM used (its envelope);
    ValueError naming what is missing."""
    env = mf.envelope or {}
    m = env.get("material") or {}
    need = ("dem.restitution_pw", "dem.friction_pw", "density_kgpm3", "youngs_modulus_Pa")
    missing = [k for k in need if k not in m]
    if missing:
        raise ValueError(f"{mf.source}: the geometric bend model needs envelope.material {', '.join(missing)} "
                         "(the DEM contact law of the fitting cases; refit with `fitting fit`)")
    contact = WallContact(float(m["dem.restitution_pw"]), float(m["dem.friction_pw"]), float(mf.wall_roughness_deg),
                          float(mf.wall_roughness_relative))
    props = {"density_kgpm3": float(m["density_kgpm3"]), "youngs_modulus_Pa": float(m["youngs_modulus_Pa"]),
             "poisson_ratio": float(m.get("poisson_ratio", 0.25)),
             "wall": {"youngs_modulus_Pa": float(m.get("wall.youngs_modulus_Pa", 2.0e11)),
                      "poisson_ratio": float(m.get("wall.poisson_ratio", 0.3))}}
    return contact, props


def _power_in_d(d_m: np.ndarray, y: np.ndarray) -> PowerLaw:
    """y = coef (d / 1 mm)^exp_d through the points (least squares in logs)."""
    y = np.maximum(np.asarray(y, float), 1e-12)
    if d_m.size < 2:
        return PowerLaw(float(y[0]))
    exp_d, log_c = np.polyfit(np.log(d_m / D_REF_M), np.log(y), 1)
    return PowerLaw(float(math.exp(log_c)), exp_d=float(exp_d))


def _velocity_law(family: str, d_m, mean, var) -> DistributionLaw:
    """The family matched to the chain's mean and variance of the normal impact velocity."""
    mean, var = np.maximum(np.asarray(mean, float), 1e-6), np.maximum(np.asarray(var, float), 1e-12)
    cv2 = var / mean ** 2
    if family == "lognormal":
        s2 = np.log1p(cv2)
        return DistributionLaw(family, {"median_mps": _power_in_d(d_m, mean * np.exp(-0.5 * s2)),
                                        "sigma_ln": _power_in_d(d_m, np.sqrt(s2))})
    if family == "gamma":
        return DistributionLaw(family, {"shape": _power_in_d(d_m, 1.0 / cv2), "scale_mps": _power_in_d(d_m, var / mean)})
    from scipy import optimize, special

    def k_of(c2):   # Weibull shape with this squared coefficient of variation
        f = lambda k: special.gamma(1 + 2 / k) / special.gamma(1 + 1 / k) ** 2 - 1 - c2  # noqa: E731
        return optimize.brentq(f, 0.11, 99.0)

    k = np.array([k_of(c) for c in np.clip(cv2, 1e-4, 50.0)])
    return DistributionLaw(family, {"scale_mps": _power_in_d(d_m, mean / special.gamma(1 + 1 / k)),
                                    "shape": _power_in_d(d_m, k)})


@functools.lru_cache(maxsize=4096)
def _stats(d_m, v_entry_mps, D_m, rd, theta_deg, contact, psi_rms_rad, props_json, seed):
    """bend_impact_stats, remembered: a calibration runs the same bends at the same entry speeds
    (rounded to 0.01 m/s, psi to 1e-4 rad: far below the chain's sampling error) many times."""
    return bend_impact_stats(d_m, v_entry_mps=v_entry_mps, D_m=D_m, radius_over_D=rd, deflection_deg=theta_deg,
                             contact=contact, psi_rms_rad=psi_rms_rad, material=json.loads(props_json), seed=seed)


def _chain_stats(mf, contact, props, bend, D, edges, flow, s0, rd: float, seed: int) -> list:
    """bend_impact_stats per size class of the file for this bend at R/D ``rd``."""
    d = np.sqrt(edges[:-1] * edges[1:]) if edges.size > 1 else edges
    u_g = float(np.asarray(flow.gas_velocity(np.array([s0])), float)[0])
    stats = []
    for i, di in enumerate(d):
        v0 = float(np.asarray(flow.particle_velocity(np.array([di]), np.array([s0])), float)[0])
        rate = float(np.asarray(mf.collision_rate_per_s("straight", "wall", np.array([di]), u_g), float)[0]) \
            if mf.has("straight", "wall") else 0.0
        psi = transverse_angle_rms_rad(rate, v0, D, di)
        stats.append(_stats(float(di), round(max(v0, 0.1), 2), D, float(rd), float(bend.deflection_deg), contact,
                            round(psi, 4), json.dumps(props, sort_keys=True), seed + i))
    return stats


def fitted_radius_over_D(mf: MachineFunctions, rd: float) -> float | None:
    """The R/D of the fitting cases nearest to ``rd`` (the envelope's range, clipped), None without one."""
    rng = (mf.envelope or {}).get("radius_over_D")
    if not rng:
        return None
    return float(min(max(rd, float(rng[0])), float(rng[-1])))


def _scaled(law: PowerLaw, d_m: np.ndarray, factor: np.ndarray, inverse: bool = False) -> PowerLaw:
    """The power law times (or over) a power law in size through ``factor`` at the sizes ``d_m``."""
    f = _power_in_d(d_m, factor)
    c, e = (1.0 / f.coef, -f.exp_d) if inverse else (f.coef, f.exp_d)
    return dataclasses.replace(law, coef=law.coef * c, exp_d=law.exp_d + e, ci95={})


def particle_laws_at_rd(mf: MachineFunctions, d_m: np.ndarray, ratio: np.ndarray) -> CollisionLaws:
    """The bend's particle-particle laws with relative velocity x ``ratio`` (per size d_m): the
    impact velocity's scale parameter and the collision rate times it (module docstring)."""
    old = mf.laws[("bend", "particle")]
    iv = old.impact_velocity
    scale = {"lognormal": "median_mps", "weibull": "scale_mps", "gamma": "scale_mps"}[iv.family]
    vel = DistributionLaw(iv.family, {**iv.params, scale: _scaled(iv.params[scale], d_m, ratio)})
    wt = old.waiting_time
    name, inverse = {"exponential": ("rate_per_s", False), "weibull": ("scale_s", True),
                     "gamma": ("scale_s", True)}[wt.family]
    wait = DistributionLaw(wt.family, {**wt.params, name: _scaled(wt.params[name], d_m, ratio, inverse)})
    return CollisionLaws(impact_velocity=vel, waiting_time=wait)


def geometric_bend_functions(mf: MachineFunctions, layout, k: int, flow, seed: int = 0) -> MachineFunctions:
    """The machine functions with the wall laws of bend ``k`` of ``layout`` from its geometry
    (module docstring). ``flow``: the solved 1D flow (particle and gas velocity at the bend entry)."""
    bend = layout.segments[k]
    contact, props = contact_of(mf)
    D = float(layout.pipe.diameter_m)
    s0 = float(layout.centreline().s_edges_m[k])
    edges = np.asarray(mf.size_classes_m, float)
    d = np.sqrt(edges[:-1] * edges[1:]) if edges.size > 1 else edges
    rd = float(bend.radius_m) / D
    stats = _chain_stats(mf, contact, props, bend, D, edges, flow, s0, rd, seed)
    n = np.array([s.impacts_per_passage for s in stats])
    old = mf.laws[("bend", "wall")]
    vel = _velocity_law(old.impact_velocity.family, d, [s.vn_mean_mps for s in stats], [s.vn_var_mps2 for s in stats])
    laws = dict(mf.laws)
    laws[("bend", "wall")] = CollisionLaws(impact_velocity=vel, waiting_time=old.waiting_time)
    rd_fit = fitted_radius_over_D(mf, rd)
    if mf.has("bend", "particle") and rd_fit is not None and abs(rd_fit - rd) > 1e-9 * rd:
        ref = _chain_stats(mf, contact, props, bend, D, edges, flow, s0, rd_fit, seed)
        ratio = np.array([s.vn_mean_mps / max(r.vn_mean_mps, 1e-9) for s, r in zip(stats, ref)])
        laws[("bend", "particle")] = particle_laws_at_rd(mf, d, ratio)
    return dataclasses.replace(mf, laws=laws, collisions_per_passage_law=_power_in_d(d, n))


def segment_machine_functions(mf: MachineFunctions, layout, flow, bend_model: str = "fitted") -> list:
    """The machine functions each segment of ``layout`` uses: the file's, carried to the layout's pipe
    diameter (straight wall rates and post-bend decay length, :func:`predictor.diameter_scaling.at_diameter`);
    with ``bend_model="geometric"`` each bend gets its own wall laws from its geometry
    (:func:`geometric_bend_functions`)."""
    if bend_model not in BEND_MODELS:
        raise ValueError(f"bend_model must be one of {', '.join(BEND_MODELS)}, not {bend_model!r}")
    key = (id(mf), id(layout), id(flow), bend_model)
    if key in _CACHE:          # the seeds of one forecast share their bends' laws
        return _CACHE[key][-1]
    from .diameter_scaling import at_diameter

    mf_line, _factor = at_diameter(mf, float(layout.pipe.diameter_m))
    out = []
    for k, seg in enumerate(layout.segments):
        geometric = bend_model == "geometric" and getattr(seg, "kind", "") == "bend" and mf.has("bend", "wall")
        out.append(geometric_bend_functions(mf_line, layout, k, flow, seed=k) if geometric else mf_line)
    _CACHE[key] = (mf, layout, flow, out)   # the objects stay referenced, so their ids stay theirs
    while len(_CACHE) > 8:
        _CACHE.pop(next(iter(_CACHE)))
    return out


_CACHE: dict = {}
