"""DEM time step limits (Rayleigh wave and Hertz contact time) and the safety check.

The explicit DEM integration of Hertz-Mindlin contacts is stable and accurate only when the
time step is a small fraction of the Rayleigh time of the smallest particle. This module
refuses a time step above ``RAYLEIGH_SAFE_FRACTION`` (20 %) of the Rayleigh limit with an
:class:`~predictor.validation.InputError` before any run starts.
"""
from __future__ import annotations

import math

from predictor.validation import InputError

RAYLEIGH_SAFE_FRACTION = 0.2   # dt <= 20 % of the Rayleigh time (common DEM practice: 10-30 %)
MIN_STEPS_PER_CONTACT = 10     # advisory: Hertz contact resolved by at least this many steps


def shear_modulus_Pa(youngs_modulus_Pa: float, poisson_ratio: float) -> float:
    """Isotropic shear modulus G = E / (2 (1 + nu))."""
    return youngs_modulus_Pa / (2.0 * (1.0 + poisson_ratio))


def rayleigh_time_step_s(radius_m: float, density_kgpm3: float, shear_modulus_Pa: float,
                         poisson_ratio: float) -> float:
    """Rayleigh time step dt_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (Li et al. 2005, Powder Technol. 160)."""
    return math.pi * radius_m * math.sqrt(density_kgpm3 / shear_modulus_Pa) / (0.1631 * poisson_ratio + 0.8766)


def effective_modulus_Pa(E1_Pa: float, nu1: float, E2_Pa: float, nu2: float) -> float:
    """Hertz effective modulus E* = 1 / ((1 - nu1^2)/E1 + (1 - nu2^2)/E2)."""
    return 1.0 / ((1.0 - nu1 ** 2) / E1_Pa + (1.0 - nu2 ** 2) / E2_Pa)


def hertz_contact_time_s(effective_mass_kg: float, effective_radius_m: float,
                         effective_modulus_Pa: float, impact_velocity_mps: float) -> float:
    """Elastic Hertz contact duration t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5) (Johnson 1985, Contact Mechanics, ch. 11)."""
    v = max(float(impact_velocity_mps), 1e-9)
    return 2.868 * (effective_mass_kg ** 2 / (effective_radius_m * effective_modulus_Pa ** 2 * v)) ** 0.2


def time_step_limits(d_min_m: float, density_kgpm3: float, youngs_modulus_Pa: float, poisson_ratio: float,
                     wall_youngs_modulus_Pa: float, wall_poisson_ratio: float,
                     v_impact_max_mps: float) -> dict:
    """Rayleigh limit of the smallest particle and Hertz contact times (particle-wall and
    particle-particle, smallest particle, impact at ``v_impact_max_mps``)."""
    R = 0.5 * d_min_m
    G = shear_modulus_Pa(youngs_modulus_Pa, poisson_ratio)
    dt_r = rayleigh_time_step_s(R, density_kgpm3, G, poisson_ratio)
    m = density_kgpm3 * math.pi / 6.0 * d_min_m ** 3
    e_pw = effective_modulus_Pa(youngs_modulus_Pa, poisson_ratio, wall_youngs_modulus_Pa, wall_poisson_ratio)
    e_pp = effective_modulus_Pa(youngs_modulus_Pa, poisson_ratio, youngs_modulus_Pa, poisson_ratio)
    tc_pw = hertz_contact_time_s(m, R, e_pw, v_impact_max_mps)
    tc_pp = hertz_contact_time_s(0.5 * m, 0.5 * R, e_pp, v_impact_max_mps)
    return {"rayleigh_dt_s": dt_r, "dt_max_s": RAYLEIGH_SAFE_FRACTION * dt_r,
            "safe_fraction": RAYLEIGH_SAFE_FRACTION,
            "hertz_contact_time_pw_s": tc_pw, "hertz_contact_time_pp_s": tc_pp,
            "v_impact_max_mps": v_impact_max_mps}


def check_time_step(dt_s: float, limits: dict, source: str = "<case>", field: str = "dem.timestep_s") -> dict:
    """Refuse ``dt_s`` above 20 % of the Rayleigh limit (InputError, CLI exit 2); returns the
    limits with the number of steps per Hertz contact and an advisory note."""
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise InputError(source, field, dt_s, "must be a positive number of seconds")
    if dt_s > limits["dt_max_s"] * (1.0 + 1e-12):
        raise InputError(source, field, dt_s,
                         f"DEM time step above {100 * RAYLEIGH_SAFE_FRACTION:.0f} % of the Rayleigh limit "
                         f"{limits['rayleigh_dt_s']:.3g} s of the smallest particle: use <= {limits['dt_max_s']:.3g} s "
                         f"(or soften the stiffness)")
    out = dict(limits)
    out["dt_s"] = dt_s
    out["dt_over_rayleigh"] = dt_s / limits["rayleigh_dt_s"]
    steps = min(limits["hertz_contact_time_pw_s"], limits["hertz_contact_time_pp_s"]) / dt_s
    out["steps_per_contact"] = steps
    out["note"] = ("" if steps >= MIN_STEPS_PER_CONTACT else
                   f"only {steps:.1f} steps per Hertz contact at {limits['v_impact_max_mps']:g} m/s "
                   f"(< {MIN_STEPS_PER_CONTACT}): impact forces poorly resolved")
    return out
