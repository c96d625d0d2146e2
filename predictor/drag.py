"""Drag of single (non-spherical) particles: drag coefficient, terminal velocity, relaxation time.

Sphericity ``phi`` is the surface of the volume-equivalent sphere over the actual surface
(phi <= 1); every diameter here is the volume-equivalent diameter. Spheres use the
`fluids` library (Haider & Levenspiel's own sphere fit, ``fluids.drag.Haider_Levenspiel``);
the non-spherical Haider-Levenspiel form is not in `fluids` and is written out here
(model_reference.md section 5.1, confirmed against three independent sources).

All functions accept numpy arrays for ``Re`` / ``d_m`` (broadcasting) unless stated.
"""
from __future__ import annotations

import math

import numpy as np
from fluids.drag import Haider_Levenspiel as _hl_sphere
from scipy.optimize import brentq

G_MPS2 = 9.80665

__all__ = [
    "haider_levenspiel_coefficients", "drag_coefficient_hl", "drag_coefficient",
    "archimedes_number", "terminal_velocity_mps", "terminal_velocity_kunii_levenspiel_mps",
    "stokes_relaxation_time_s", "relaxation_time_s", "particle_reynolds",
]


def haider_levenspiel_coefficients(sphericity: float) -> tuple[float, float, float, float]:
    """A, B, C, D of Haider & Levenspiel (1989, Powder Technol. 58, 63, eq. 10): A = exp(2.3288 - 6.4581 phi + 2.4486 phi^2), B = 0.0964 + 0.5565 phi, C = exp(4.905 - 13.8944 phi + 18.4222 phi^2 - 10.2599 phi^3), D = exp(1.4681 + 12.2584 phi - 20.7322 phi^2 + 15.8855 phi^3)."""
    p = float(sphericity)
    if not 0.0 < p <= 1.0:
        raise ValueError(f"sphericity must be in (0, 1], got {p}")
    A = math.exp(2.3288 - 6.4581 * p + 2.4486 * p ** 2)
    B = 0.0964 + 0.5565 * p
    C = math.exp(4.905 - 13.8944 * p + 18.4222 * p ** 2 - 10.2599 * p ** 3)
    D = math.exp(1.4681 + 12.2584 * p - 20.7322 * p ** 2 + 15.8855 * p ** 3)
    return A, B, C, D


def drag_coefficient_hl(Re, sphericity: float):
    """Non-spherical drag, Haider & Levenspiel (1989) eq. 10: C_D = 24/Re (1 + A Re^B) + C / (1 + D/Re), Re on the volume-equivalent diameter."""
    A, B, C, D = haider_levenspiel_coefficients(sphericity)
    Re = np.asarray(Re, dtype=float)
    return 24.0 / Re * (1.0 + A * Re ** B) + C / (1.0 + D / Re)


def drag_coefficient(Re, sphericity: float = 1.0):
    """Drag coefficient used by the predictor: fluids.drag.Haider_Levenspiel (sphere fit C_D = 24/Re (1 + 0.1806 Re^0.6459) + 0.4251/(1 + 6880.95/Re), HL 1989) for phi = 1, else the non-spherical HL form."""
    Re = np.maximum(np.asarray(Re, dtype=float), 1e-12)
    if sphericity >= 1.0:
        return _hl_sphere(Re)
    return drag_coefficient_hl(Re, sphericity)


def particle_reynolds(d_m, slip_mps, rho_g_kgpm3: float, mu_Pas: float):
    """Particle Reynolds number Re = rho_g |u_g - u_p| d / mu (volume-equivalent d)."""
    return rho_g_kgpm3 * np.abs(slip_mps) * np.asarray(d_m, dtype=float) / mu_Pas


def archimedes_number(d_m, rho_p_kgpm3: float, rho_g_kgpm3: float, mu_Pas: float, g_mps2: float = G_MPS2):
    """Archimedes number Ar = g d^3 rho_g (rho_p - rho_g) / mu^2 (e.g. Kalman et al. 2005)."""
    d = np.asarray(d_m, dtype=float)
    return g_mps2 * d ** 3 * rho_g_kgpm3 * (rho_p_kgpm3 - rho_g_kgpm3) / mu_Pas ** 2


def terminal_velocity_mps(d_m: float, rho_p_kgpm3: float, rho_g_kgpm3: float, mu_Pas: float,
                          sphericity: float = 1.0, g_mps2: float = G_MPS2) -> float:
    """Terminal velocity from the force balance 3/4 C_D(Re) rho_g u_t^2 / d = (rho_p - rho_g) g, C_D from :func:`drag_coefficient`, solved with brentq (scalar d)."""
    d = float(d_m)
    if d <= 0 or rho_p_kgpm3 <= rho_g_kgpm3:
        raise ValueError("need d > 0 and rho_p > rho_g")
    w = (rho_p_kgpm3 - rho_g_kgpm3) * g_mps2

    def balance(u):
        Re = rho_g_kgpm3 * u * d / mu_Pas
        return 0.75 * float(drag_coefficient(Re, sphericity)) * rho_g_kgpm3 * u * u / d - w

    # Stokes velocity is an upper bound for the creeping-flow part, C_D >= C_min gives another
    u_stokes = w * d * d / (18.0 * mu_Pas)
    u_hi = min(u_stokes, math.sqrt(4.0 * d * w / (3.0 * 0.05 * rho_g_kgpm3))) * 1.01 + 1e-12
    while balance(u_hi) < 0:
        u_hi *= 2.0
    return brentq(balance, 0.0, u_hi, xtol=1e-14, rtol=1e-12)


def terminal_velocity_kunii_levenspiel_mps(d_m, rho_p_kgpm3: float, rho_g_kgpm3: float, mu_Pas: float,
                                           sphericity: float = 1.0, g_mps2: float = G_MPS2):
    """Explicit terminal velocity (Kunii & Levenspiel 1991 eq. 3.33, from Haider & Levenspiel; 0.5 < phi <= 1): d* = d [g rho_g (rho_p - rho_g)/mu^2]^(1/3), u* = [18/d*^2 + (2.335 - 1.744 phi)/d*^0.5]^-1, u_t = u* [mu g (rho_p - rho_g)/rho_g^2]^(1/3)."""
    d = np.asarray(d_m, dtype=float)
    dr = rho_p_kgpm3 - rho_g_kgpm3
    d_star = d * (g_mps2 * rho_g_kgpm3 * dr / mu_Pas ** 2) ** (1.0 / 3.0)
    u_star = 1.0 / (18.0 / d_star ** 2 + (2.335 - 1.744 * sphericity) / np.sqrt(d_star))
    return u_star * (mu_Pas * g_mps2 * dr / rho_g_kgpm3 ** 2) ** (1.0 / 3.0)


def stokes_relaxation_time_s(d_m, rho_p_kgpm3: float, mu_Pas: float):
    """Stokes relaxation time tau_p = rho_p d^2 / (18 mu) (creeping flow)."""
    return rho_p_kgpm3 * np.asarray(d_m, dtype=float) ** 2 / (18.0 * mu_Pas)


def relaxation_time_s(d_m, slip_mps, rho_p_kgpm3: float, rho_g_kgpm3: float, mu_Pas: float,
                      sphericity: float = 1.0):
    """Particle relaxation time at finite Re: tau_p = 4 rho_p d / (3 rho_g C_D |u_g - u_p|) = tau_Stokes * 24 / (C_D Re)."""
    d = np.asarray(d_m, dtype=float)
    slip = np.maximum(np.abs(np.asarray(slip_mps, dtype=float)), 1e-12)
    Re = rho_g_kgpm3 * slip * d / mu_Pas
    return 4.0 * rho_p_kgpm3 * d / (3.0 * rho_g_kgpm3 * drag_coefficient(Re, sphericity) * slip)
