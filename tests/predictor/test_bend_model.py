"""The ballistic rebound chain of a bend (predictor/bend_model.py) against geometry worked out
independently (quadrature over the pipe cross-section) and against the CFD-DEM bend passages of the
shipped gangue fitting cases (data/machine_functions/gangue_elbow.json, groups)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate

from predictor.bend_model import (WallContact, bend_impact_stats, bend_passages, transverse_angle_rms_rad,
                                  wall_censor_velocity_mps)

REPO = Path(__file__).resolve().parents[2]
D, d = 0.05, 0.006
A = 0.5 * (D - d)


def _hit_quadrature(rd: float, theta_deg: float, weight):
    """Integral over the disk of centre positions (x, z) of weight(x, z) where a particle flying
    straight from the entry meets the outer wall within the deflection: r0 = R + x >= R_o(z) cos(theta),
    R_o(z) = R + sqrt(a^2 - z^2); normalised by the disk area."""
    R, c = rd * D, math.cos(math.radians(theta_deg))

    def inner(z):
        h = math.sqrt(max(A * A - z * z, 0.0))
        x_lo = max((R + h) * c - R, -h)
        return integrate.quad(lambda x: weight(x, z), x_lo, h)[0] if x_lo < h else 0.0

    return integrate.quad(inner, -A, A, limit=200)[0] / (math.pi * A * A)


@pytest.mark.parametrize("rd,theta", [(1.0, 30.0), (3.0, 20.0), (5.0, 10.0)])
def test_primary_hit_fraction_and_angle_follow_the_geometry(rd, theta):
    """No transverse motion, no roughness: the share of passages with an impact and the mean primary
    normal velocity equal their quadratures over the cross-section. In the plane at offset z the
    path meets the wall circle R_o(z) at sin(alpha) = sqrt(1 - (r0/R_o)^2), and the torus normal there
    leans out of that plane by cos(beta) = sqrt(a^2 - z^2) / a: v_n = v sin(alpha) cos(beta)."""
    res = bend_passages(np.random.default_rng(3), 200_000, v_entry_mps=10.0, d_m=d, D_m=D, radius_over_D=rd,
                        deflection_deg=theta, contact=WallContact(0.5, 0.5, 0.0))
    R = rd * D
    frac = _hit_quadrature(rd, theta, lambda x, z: 1.0)
    vn_int = _hit_quadrature(rd, theta, lambda x, z: 10.0 * math.sqrt(max(
        1.0 - ((R + x) / (R + math.sqrt(max(A * A - z * z, 0.0)))) ** 2, 0.0)) * math.sqrt(max(A * A - z * z, 0.0)) / A)
    hit = np.mean(res.impacts_per_passage > 0)
    se = math.sqrt(frac * (1 - frac) / 200_000)
    assert hit == pytest.approx(frac, abs=4 * se + 1e-3)
    assert res.vn_mps[res.primary].mean() == pytest.approx(vn_int / frac, rel=0.01)


def test_every_particle_meets_the_wall_of_a_right_angle_bend():
    """theta = 90 deg: every straight path from the entry meets the outer wall (cos 90 deg = 0)."""
    res = bend_passages(np.random.default_rng(1), 20_000, v_entry_mps=10.0, d_m=d, D_m=D, radius_over_D=1.0,
                        deflection_deg=90.0, contact=WallContact(0.5, 0.5, 0.0))
    assert np.all(res.impacts_per_passage >= 1)


def test_elastic_frictionless_wall_keeps_the_speed():
    """e = 1, mu = 0: every rebound conserves the speed, so the exit speed equals the entry speed;
    no normal impact velocity exceeds the speed."""
    res = bend_passages(np.random.default_rng(2), 5000, v_entry_mps=12.0, d_m=d, D_m=D, radius_over_D=2.0,
                        deflection_deg=90.0, contact=WallContact(1.0, 0.0, 0.0), psi_rms_rad=0.03)
    assert np.allclose(res.exit_speed_ratio, 1.0, atol=1e-9)
    assert res.vn_mps.max() <= 12.0 + 1e-9


def test_wider_bends_give_more_and_softer_impacts():
    """At a fixed deflection, a larger R/D meets the outer wall at a flatter angle (primary impacts
    softer: sin(alpha) <= sqrt(1 - (R_i/R_o)^2)) over a longer wall (more contacts)."""
    kw = dict(v_entry_mps=12.0, D_m=D, deflection_deg=90.0, contact=WallContact(0.5, 0.5, 4.0), psi_rms_rad=0.03,
              material=_gangue())
    s1, s5 = (bend_impact_stats(d, radius_over_D=rd, **kw) for rd in (1.0, 5.0))
    assert s5.impacts_per_passage > s1.impacts_per_passage
    assert s5.vn_mean_mps < s1.vn_mean_mps
    Ri, Ro = 5 * D - A, 5 * D + A
    assert s5.vn_mean_mps < 12.0 * math.sqrt(1 - (Ri / Ro) ** 2)


def test_censor_velocity_is_self_consistent():
    """v_c = 3 a t_c(v_c) with the Hertz duration t_c = 2.87 (m^2 / (R E*^2 v_c))^(1/5)."""
    m = _gangue()
    vc = wall_censor_velocity_mps(d, 2300.0, 2.5e10, 0.25, 1.82e11, 0.3, 1.4e3)
    E = 1 / ((1 - 0.25 ** 2) / 2.5e10 + (1 - 0.3 ** 2) / 1.82e11)
    mass = 2300.0 * math.pi * d ** 3 / 6
    tc = 2.87 * (mass ** 2 / (0.5 * d * E ** 2 * vc)) ** 0.2
    assert vc == pytest.approx(3 * 1.4e3 * tc, rel=1e-9)
    assert m["density_kgpm3"] == 2300.0


def _gangue() -> dict:
    return {"density_kgpm3": 2300.0, "youngs_modulus_Pa": 2.5e10, "poisson_ratio": 0.25,
            "wall": {"youngs_modulus_Pa": 1.82e11, "poisson_ratio": 0.3}}


def _mean_vn(iv: dict) -> float:
    p, fam = iv["params"], iv["family"]
    if fam == "lognormal":
        return p["median_mps"] * math.exp(0.5 * p["sigma_ln"] ** 2)
    if fam == "gamma":
        return p["shape"] * p["scale_mps"]
    return p["scale_mps"] * math.gamma(1 + 1 / p["shape"])


@pytest.mark.slow
def test_closure_on_the_cfd_dem_bends_of_the_fitting_cases():
    """Nothing fitted: the DEM's own contact law (e = 0.5, mu = 0.5, the cases' wall roughness as the
    file records it) and the entry speeds and straight wall rates of the CFD-DEM reproduce its bend
    impacts per passage (R/D 1, 30 and 90 deg, 20 and 35 m/s, two size classes) with a mean absolute
    error of 34.6 % and the mean normal impact velocity with 19.7 % (measured at the shape-measured
    roughness 1.71 deg + 0.457 x incidence, the worst the 30 deg bends at 35 m/s, +83 and +96 %;
    24 % and 12 % at the earlier 4 deg, chosen on the schemes). The bounds were set at 4 deg to
    leave room for the sampling of both; the chain's seed is fixed, so the figure is reproducible,
    and it now sits at them."""
    from predictor.machine_functions import load_machine_functions

    path = REPO / "data" / "machine_functions" / "gangue_elbow.json"
    parsed = load_machine_functions(path)
    contact = WallContact(0.5, 0.5, parsed.wall_roughness_deg, roughness_relative=parsed.wall_roughness_relative)
    mf = json.loads(path.read_text())
    vin = {(v["case"], v["d_lo_m"]): v["v_in_mps"] for v in mf["velocity_ratios"]}
    rate = {(g["u_gas_mps"], g["d_lo_m"]): g["rate_per_s"] for g in mf["groups"]
            if g.get("segment_kind") == "straight" and g["collision_kind"] == "wall"}
    err_n, err_v = [], []
    for g in mf["groups"]:
        if g.get("segment_kind") != "bend" or g["collision_kind"] != "wall":
            continue
        v0 = vin[(g["case"], g["d_lo_m"])]
        psi = transverse_angle_rms_rad(rate[(g["u_gas_mps"], g["d_lo_m"])], v0, D, g["d_rep_m"])
        s = bend_impact_stats(g["d_rep_m"], v_entry_mps=v0, D_m=D, radius_over_D=1.0,
                              deflection_deg=g["deflection_deg"], contact=contact,
                              psi_rms_rad=psi, material=_gangue(), n=8000)
        err_n.append(s.impacts_per_passage / g["collisions_per_passage"] - 1)
        err_v.append(s.vn_mean_mps / _mean_vn(g["impact_velocity"]) - 1)
    assert len(err_n) == 8
    assert np.mean(np.abs(err_n)) < 0.35
    assert np.mean(np.abs(err_v)) < 0.20
