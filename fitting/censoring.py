"""Which contacts are impacts: a physical threshold on the normal approach velocity.

A resting, rolling or enduring contact has a normal velocity of the order of what gravity
adds during one contact: v ~ g t_c. Contacts slower than v_c = 3 g t_c(v_c) are not impacts
and are left out of every machine function (velocity distributions *and* collision counts,
so rates and velocities stay consistent). In a bend a sliding particle is pressed on the
outer wall by the centripetal acceleration v^2/R, which then replaces g for wall contacts
when larger (v: the median particle speed at the group's contacts, R: the bend radius). t_c is the Hertz contact duration, which itself
depends on v; the self-consistent solution is closed-form (see ``censor_threshold_mps``).

Material properties are taken from the log metadata (``material`` or ``case.material``:
``density_kgpm3``, ``youngs_modulus_Pa``, ``poisson_ratio``, ``wall.{youngs_modulus_Pa,
poisson_ratio}``; a DEM-softened modulus ``dem.youngs_modulus_Pa`` wins if given). Without
them the conservative reference below is used: a soft DEM particle (E = 5 MPa) of density
2500 kg/m^3 has a long contact, hence a high threshold (about 0.06 m/s at d = 10 mm).
"""
from __future__ import annotations

import math

G_MPS2 = 9.81
REFERENCE_MATERIAL = {"density_kgpm3": 2500.0, "youngs_modulus_Pa": 5.0e6, "poisson_ratio": 0.25,
                      "wall": {"youngs_modulus_Pa": 2.0e11, "poisson_ratio": 0.3}}


def effective_modulus_Pa(E1_Pa: float, nu1: float, E2_Pa: float, nu2: float) -> float:
    """Hertz effective modulus 1/E* = (1-nu1^2)/E1 + (1-nu2^2)/E2 (Johnson, Contact Mechanics, 1985, eq. 4.22)."""
    return 1.0 / ((1.0 - nu1 ** 2) / E1_Pa + (1.0 - nu2 ** 2) / E2_Pa)


def hertz_contact_time_s(m_eff_kg: float, R_eff_m: float, E_eff_Pa: float, v_mps: float) -> float:
    """Hertz impact duration t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5) (Johnson 1985, eq. 11.24)."""
    return 2.87 * (m_eff_kg ** 2 / (R_eff_m * E_eff_Pa ** 2 * v_mps)) ** 0.2


def censor_threshold_mps(m_eff_kg: float, R_eff_m: float, E_eff_Pa: float, factor: float = 3.0,
                         g_mps2: float = G_MPS2) -> float:
    """Self-consistent v_c = factor g t_c(v_c) = (factor g 2.87)^(5/6) (m*^2/(R* E*^2))^(1/6) [D]."""
    return (factor * g_mps2 * 2.87) ** (5.0 / 6.0) * (m_eff_kg ** 2 / (R_eff_m * E_eff_Pa ** 2)) ** (1.0 / 6.0)


def _props(material: dict | None) -> tuple[float, float, float, float, float, str]:
    src = "log metadata material"
    m = material if isinstance(material, dict) else None
    try:
        rho = float(m["density_kgpm3"])
        E = float(m["youngs_modulus_Pa"])
        nu = float(m.get("poisson_ratio", 0.25))
        dem = m.get("dem") if isinstance(m.get("dem"), dict) else {}
        if dem.get("youngs_modulus_Pa"):
            E = min(E, float(dem["youngs_modulus_Pa"]))
        wall = m.get("wall") if isinstance(m.get("wall"), dict) else {}
        Ew = float(wall.get("youngs_modulus_Pa", 2.0e11))
        nuw = float(wall.get("poisson_ratio", 0.3))
    except (TypeError, KeyError, ValueError):
        r = REFERENCE_MATERIAL
        rho, E, nu = r["density_kgpm3"], r["youngs_modulus_Pa"], r["poisson_ratio"]
        Ew, nuw = r["wall"]["youngs_modulus_Pa"], r["wall"]["poisson_ratio"]
        src = "conservative reference (E = 5 MPa, rho = 2500 kg/m^3)"
    return rho, E, nu, Ew, nuw, src


def pressing_acceleration_mps2(speed_mps: float | None = None, bend_radius_m: float | None = None) -> float:
    """Acceleration pressing a sliding particle onto the wall: a = max(g, v^2 / R_bend) (centripetal in a bend) [D]."""
    if speed_mps is None or bend_radius_m is None or not bend_radius_m > 0 or not math.isfinite(speed_mps):
        return G_MPS2
    return max(G_MPS2, speed_mps ** 2 / bend_radius_m)


def group_threshold_mps(material: dict | None, collision_kind: str, d_m: float,
                        accel_mps2: float = G_MPS2) -> tuple[float, str]:
    """Threshold for equal spheres of diameter d_m (particle-particle) or a sphere on the wall;
    ``accel_mps2`` replaces g where a particle is pressed harder on the wall (bends)."""
    rho, E, nu, Ew, nuw, src = _props(material)
    m = rho * math.pi * d_m ** 3 / 6.0
    R = 0.5 * d_m
    if collision_kind == "wall":
        return censor_threshold_mps(m, R, effective_modulus_Pa(E, nu, Ew, nuw), g_mps2=accel_mps2), src
    return censor_threshold_mps(0.5 * m, 0.5 * R, effective_modulus_Pa(E, nu, E, nu), g_mps2=accel_mps2), src
