"""Steady 1D gas-solid flow (predictor.flow1d): gas-only limits, bends, terminal velocity,
pressure boundary conditions, conservation."""
from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fluids.compressible import isothermal_gas
from fluids.fittings import bend_rounded
from fluids.friction import friction_factor
from hypothesis import given, settings
from hypothesis import strategies as st

from predictor.drag import terminal_velocity_kunii_levenspiel_mps, terminal_velocity_mps
from predictor.flow1d import (FlowError, bend_loss_coefficient, darcy_weisbach_pressure_drop_Pa,
                              gas_only_pressure_drop_Pa, solids_friction_fanning, solve_flow)
from predictor.layout import G_MPS2, load_layout, parse_layout
from predictor.material import load_material
from predictor.regime import RegimeError

ROOT = Path(__file__).resolve().parents[2]
MATERIAL = load_material(ROOT / "data/materials/gangue.toml")


def make_layout(segments, *, D=0.05, u=20.0, m_g=None, P=101325.0, at="inlet", m_s=0.0,
                edges=(0.009, 0.011), fractions=(1.0,), rough=1e-6, T=293.15):
    gas = {"pressure_Pa": P, "pressure_at": at, "temperature_K": T}
    if m_g is None:
        gas["superficial_velocity_mps"] = u
    else:
        gas["mass_flow_kgps"] = m_g
    return parse_layout({
        "format_version": 1, "pipe": {"diameter_m": D, "roughness_m": rough}, "gas": gas,
        "solids": {"mass_flow_kgps": m_s, "psd": {"edges_m": list(edges), "mass_fractions": list(fractions)}},
        "segments": copy.deepcopy(segments)})


def straight(L, incl=None):
    s = {"kind": "straight", "length_m": L}
    if incl is not None:
        s["inclination_deg"] = incl
    return s


def bend(defl=90.0, rd=1.5, plane="horizontal"):
    return {"kind": "bend", "deflection_deg": defl, "radius_over_D": rd, "plane": plane}


def gas_props(lay, P):
    rho = P / (lay.gas.gas_constant_JpkgK * lay.gas.temperature_K)
    return rho, lay.gas.viscosity_Pas


# --------------------------------------------------------------------------- gas only
def test_short_line_matches_darcy_weisbach():
    # dP/P ~ 1e-4: compressibility (gas acceleration, density change) below 1e-3 of dP
    u = 5.0
    lay = make_layout([straight(2.0)], u=u)
    flow = solve_flow(lay, MATERIAL)
    rho, mu = gas_props(lay, 101325.0)
    D = lay.pipe.diameter_m
    fD = friction_factor(rho * u * D / mu, eD=1e-6 / D, Method="Colebrook")
    dp_dw = fD * 2.0 / D * 0.5 * rho * u ** 2
    assert flow.pressure_drop_Pa == pytest.approx(dp_dw, rel=1e-3)
    assert darcy_weisbach_pressure_drop_Pa(2.0, D, rho, u, fD) == pytest.approx(dp_dw)
    assert flow.friction_factor_darcy == pytest.approx(fD)
    # Darcy = 4 Fanning
    assert fD == pytest.approx(4 * friction_factor(rho * u * D / mu, eD=1e-6 / D, Method="Colebrook", Darcy=False))


def test_long_line_matches_isothermal_compressible_formula():
    D, L, m_g, P1 = 0.1, 1000.0, 0.35, 3.0e5
    lay = make_layout([straight(L)], D=D, m_g=m_g, P=P1, rough=2e-5)
    flow = solve_flow(lay, MATERIAL, rtol=1e-8)
    rho1, mu = gas_props(lay, P1)
    A = math.pi * D * D / 4
    fD = friction_factor(m_g * D / (A * mu), eD=2e-5 / D, Method="Colebrook")
    P2 = isothermal_gas(rho=rho1, fd=fD, P1=P1, L=L, D=D, m=m_g)
    assert (P1 - P2) / P1 > 0.1  # really compressible
    assert flow.outlet_pressure_Pa == pytest.approx(P2, rel=1e-6)
    assert flow.pressure_drop_Pa == pytest.approx(P1 - P2, rel=1e-5)
    # the default tolerance (rtol 1e-5) stays within 1e-4 of the pressure drop
    assert solve_flow(lay, MATERIAL).pressure_drop_Pa == pytest.approx(P1 - P2, rel=1e-4)
    # the incompressible formula would be clearly off
    assert abs(darcy_weisbach_pressure_drop_Pa(L, D, rho1, m_g / (rho1 * A), fD) - (P1 - P2)) > 0.05 * (P1 - P2)


def test_vertical_gas_only_adds_hydrostatic_head():
    lay = make_layout([straight(10.0, 90.0)], u=10.0)
    flat = make_layout([straight(10.0)], u=10.0)
    rho, _ = gas_props(lay, 101325.0)
    dp = solve_flow(lay, MATERIAL).pressure_drop_Pa - solve_flow(flat, MATERIAL).pressure_drop_Pa
    assert dp == pytest.approx(rho * G_MPS2 * 10.0, rel=2e-3)


@pytest.mark.parametrize("defl, rd", [(90.0, 1.0), (90.0, 1.5), (30.0, 3.0), (60.0, 1.5)])
def test_bend_loss_is_half_rho_v2_K(defl, rd):
    lay = make_layout([straight(1.0), bend(defl, rd), straight(1.0)], u=20.0)
    flow = solve_flow(lay, MATERIAL)
    D = lay.pipe.diameter_m
    s0, s1 = lay.centreline().segments[1].s_start_m, lay.centreline().segments[1].s_end_m
    P0, P1 = flow.pressure(s0), flow.pressure(s1)
    rho = float(P0) / (lay.gas.gas_constant_JpkgK * lay.gas.temperature_K)
    u = flow.gas_mass_flow_kgps / (rho * lay.pipe.area_m2)
    Re = flow.gas_mass_flow_kgps * D / (lay.pipe.area_m2 * lay.gas.viscosity_Pas)
    K = bend_rounded(D, defl, rc=rd * D, Re=Re, roughness=1e-6, method="Rennels")
    assert flow.bend_K[1] == pytest.approx(K)
    assert P0 - P1 == pytest.approx(0.5 * rho * u * u * K, rel=1e-9)
    assert flow.bend_pressure_drop_Pa[1] == pytest.approx(0.5 * rho * u * u * K, rel=1e-12)
    assert flow.bend_inlet_u_g_mps[1] == pytest.approx(u)


def test_rennels_K_against_paper_value():
    # the paper takes K = 0.25 for R/D = 1, 90 deg; Rennels gives ~0.32 (D = 50 mm, Re ~ 7e4)
    K = bend_loss_coefficient(0.05, 90.0, 0.05, 7e4, 1e-6)
    assert 0.25 < K < 0.35
    assert bend_loss_coefficient(0.05, 90.0, 0.075, 7e4, 1e-6) < K  # gentler bend, smaller loss


def test_vertical_plane_bend_includes_gas_head():
    lay = make_layout([straight(1.0), bend(90.0, 2.0, "up"), straight(1.0)], u=20.0)
    flow = solve_flow(lay, MATERIAL)
    g = lay.centreline().segments[1]
    P0, P1 = flow.pressure(g.s_start_m), flow.pressure(g.s_end_m)
    rho = float(P0) / (lay.gas.gas_constant_JpkgK * lay.gas.temperature_K)
    dz = g.end_m[2] - g.start_m[2]
    assert dz == pytest.approx(g.radius_m)
    assert P0 - P1 == pytest.approx(flow.bend_pressure_drop_Pa[1] + rho * G_MPS2 * dz, rel=1e-9)


def test_gas_only_helper():
    lay = make_layout([straight(5.0), bend(), straight(5.0)], m_s=1.0)
    dp_gas = gas_only_pressure_drop_Pa(lay)
    assert 0 < dp_gas < solve_flow(lay, MATERIAL).pressure_drop_Pa


# --------------------------------------------------------------------------- particles
def test_terminal_velocity_in_long_vertical_leg():
    # tiny solids flow, wide pipe, no solids wall friction: slip -> Haider-Levenspiel u_t
    mat = replace(MATERIAL, sphericity=0.8)
    lay = make_layout([straight(60.0, 90.0)], D=0.2, u=10.0, m_s=1e-6, edges=(0.9e-3, 1.1e-3))
    flow = solve_flow(lay, mat, solids_friction_factor=0.0)
    d = flow.d_class_m[0]
    slip = flow.u_g_interstitial_mps[-1] - flow.u_p_mps[0, -1]
    ut = terminal_velocity_mps(d, mat.density_kgpm3, flow.rho_g_kgpm3[-1], lay.gas.viscosity_Pas, 0.8)
    assert slip == pytest.approx(ut, rel=1e-3)
    # in a horizontal pipe (no gravity along the flow) the slip goes to ~0 instead
    flat = make_layout([straight(60.0)], D=0.2, u=10.0, m_s=1e-6, edges=(0.9e-3, 1.1e-3))
    f2 = solve_flow(flat, mat, solids_friction_factor=0.0)
    assert f2.u_g_interstitial_mps[-1] - f2.u_p_mps[0, -1] < 0.05 * ut


def test_particles_stall_when_gas_is_slower_than_terminal_velocity():
    lay = make_layout([straight(20.0, 90.0)], D=0.1, u=3.0, m_s=1e-3, edges=(0.009, 0.011))
    with pytest.raises(FlowError) as exc:
        solve_flow(lay, MATERIAL)
    assert isinstance(exc.value, RegimeError)
    assert "raise the gas velocity" in str(exc.value)


def test_pressure_target_at_outlet_and_inlet():
    segs = [straight(10.0), bend(), straight(5.0, None), bend(90.0, 2.0, "horizontal"), straight(8.0)]
    out = make_layout(segs, u=22.0, m_s=0.5, at="outlet", P=1.5e5, edges=(1e-3, 2e-3, 4e-3, 8e-3), fractions=(0.3, 0.4, 0.3))
    f_out = solve_flow(out, MATERIAL, rtol=1e-7)
    # the shooting meets the target to half the march tolerance of the pressure drop
    assert f_out.outlet_pressure_Pa == pytest.approx(1.5e5, abs=0.5e-7 * f_out.pressure_drop_Pa + 1e-6)
    # the same line with the shot inlet pressure given at the inlet reproduces it
    inl = replace(out, gas=replace(out.gas, pressure_Pa=f_out.inlet_pressure_Pa, pressure_at="inlet"))
    f_in = solve_flow(inl, MATERIAL, rtol=1e-7)
    assert f_in.inlet_pressure_Pa == f_out.inlet_pressure_Pa
    assert f_in.outlet_pressure_Pa == pytest.approx(1.5e5, abs=1e-6 * f_out.pressure_drop_Pa)
    assert np.allclose(f_in.u_p_mps[:, -1], f_out.u_p_mps[:, -1], rtol=1e-4)


def test_pressure_target_with_gas_mass_flow():
    lay = make_layout([straight(200.0), bend(), straight(200.0)], D=0.08, m_g=0.12, at="outlet",
                      m_s=0.6, edges=(1e-3, 3e-3))
    f = solve_flow(lay, MATERIAL)
    assert f.outlet_pressure_Pa == pytest.approx(101325.0, abs=0.5e-5 * f.pressure_drop_Pa)
    assert f.pressure_drop_Pa > 1e4
    assert f.gas_mass_flow_kgps == pytest.approx(0.12)


def test_mass_conservation_and_stations():
    segs = [straight(5.0), bend(), straight(5.0, None), bend(90.0, 1.5, "up"), straight(4.0), bend(90.0, 1.5, "down"), straight(3.0)]
    lay = make_layout(segs, u=25.0, m_s=0.8, at="outlet", edges=(1e-3, 2e-3, 4e-3, 8e-3, 1.2e-2), fractions=(0.1, 0.3, 0.4, 0.2))
    f = solve_flow(lay, MATERIAL)
    A = lay.pipe.area_m2
    # gas: rho_g u_g A = m_g at every station
    assert np.allclose(f.rho_g_kgpm3 * f.u_g_mps * A, f.gas_mass_flow_kgps, rtol=1e-12)
    assert np.allclose(f.u_g_interstitial_mps * (1 - f.alpha_s), f.u_g_mps)
    # solids: sum_i rho_p alpha_i u_i A = m_s at every station
    m_cls = f.solids_mass_flow_class_kgps
    alpha_i = m_cls[:, None] / (MATERIAL.density_kgpm3 * f.u_p_mps * A)
    assert np.allclose(alpha_i.sum(axis=0), f.alpha_s)
    assert np.allclose((MATERIAL.density_kgpm3 * alpha_i * f.u_p_mps * A).sum(axis=0), 0.8)
    assert m_cls.sum() == pytest.approx(0.8)
    assert f.solids_loading_ratio == pytest.approx(0.8 / f.gas_mass_flow_kgps)
    # every segment start and end is a station, stations increase strictly
    for e in lay.centreline().s_edges_m:
        assert np.min(np.abs(f.s_m - e)) < 1e-9
    assert np.all(np.diff(f.s_m) > 0)
    assert set(np.unique(f.segment_index)) == set(range(len(segs)))
    # pressure falls monotonically except where the gas goes down the bend/vertical leg
    assert f.pressure_drop_Pa > 0


def test_bend_velocity_ratio_default_sliding_law_and_callable():
    segs = [straight(3.0), bend(90.0, 1.5), straight(3.0)]
    lay = make_layout(segs, u=25.0, m_s=0.2, edges=(1e-3, 2e-3, 4e-3, 8e-3), fractions=(0.3, 0.4, 0.3))
    cl = lay.centreline().segments[1]
    f = solve_flow(lay, MATERIAL)
    i0 = np.argmin(np.abs(f.s_m - cl.s_start_m))
    i1 = np.argmin(np.abs(f.s_m - cl.s_end_m))
    eta = math.exp(-MATERIAL.dem.friction_pw * math.pi / 2)
    assert np.allclose(f.u_p_mps[:, i1] / f.u_p_mps[:, i0], eta, rtol=1e-10)
    calls = []

    def ratio(d_m, u_gas_mps, deflection_deg):
        calls.append((d_m, u_gas_mps, deflection_deg))
        return 0.3 + 40.0 * d_m

    f2 = solve_flow(lay, MATERIAL, bend_velocity_ratio=ratio)
    assert np.allclose(f2.u_p_mps[:, i1] / f2.u_p_mps[:, i0], 0.3 + 40.0 * f2.d_class_m, rtol=1e-10)
    assert {c[2] for c in calls} == {90.0}
    assert all(c[1] == pytest.approx(f2.bend_inlet_u_g_mps[1]) for c in calls)
    # the slower particles after the bend re-accelerate: velocity rises along the last straight
    last = f2.segment_index == 2
    assert np.all(np.diff(f2.u_p_mps[:, last], axis=1) > 0)


def test_solids_raise_pressure_drop_and_lag_the_gas():
    lay = make_layout([straight(10.0), bend(), straight(10.0)], u=25.0, m_s=0.5)
    f = solve_flow(lay, MATERIAL)
    assert f.pressure_drop_Pa > 1.5 * gas_only_pressure_drop_Pa(lay)
    assert np.all(f.u_p_mps < f.u_g_interstitial_mps)
    more = solve_flow(lay, MATERIAL, solids_friction_factor=2.0)
    assert more.pressure_drop_Pa > f.pressure_drop_Pa


def test_particle_velocity_interpolation():
    lay = make_layout([straight(5.0)], u=25.0, m_s=0.2, edges=(1e-3, 2e-3, 4e-3, 8e-3), fractions=(0.2, 0.3, 0.5))
    f = solve_flow(lay, MATERIAL)
    s = np.array([0.0, 1.234, 5.0])
    for i, d in enumerate(f.d_class_m):
        assert np.allclose(f.particle_velocity(d, s), np.interp(s, f.s_m, f.u_p_mps[i]))
    # geometric mid-point between two classes is the mean in log d
    dm = math.sqrt(f.d_class_m[0] * f.d_class_m[1])
    v = f.particle_velocity(dm, 2.0)
    assert v == pytest.approx(0.5 * (f.particle_velocity(f.d_class_m[0], 2.0) + f.particle_velocity(f.d_class_m[1], 2.0)))
    # flat outside the class range, vectorised over (d, s)
    assert f.particle_velocity(1e-6, 2.0) == pytest.approx(f.particle_velocity(f.d_class_m[0], 2.0))
    assert f.particle_velocity(0.02, 2.0) == pytest.approx(f.particle_velocity(f.d_class_m[-1], 2.0))
    out = f.particle_velocity(np.array([[1e-3], [5e-3]]), np.array([0.5, 1.0, 4.0]))
    assert out.shape == (2, 3)
    assert f.gas_velocity(2.0) == pytest.approx(np.interp(2.0, f.s_m, f.u_g_mps))
    assert f.solids_fraction(2.0) == pytest.approx(np.interp(2.0, f.s_m, f.alpha_s))
    t = f.residence_time_s(f.d_class_m[1], 0.0, 5.0)
    assert t == pytest.approx(np.trapezoid(1 / f.u_p_mps[1], f.s_m), rel=1e-6)


def test_d_class_override_keeps_mass():
    lay = make_layout([straight(3.0)], u=25.0, m_s=0.3, edges=(1e-3, 2e-3, 4e-3), fractions=(0.4, 0.6))
    f = solve_flow(lay, MATERIAL, d_class_m=[1e-3, 3e-3, 6e-3])
    assert f.u_p_mps.shape == (3, len(f.s_m))
    assert f.solids_mass_flow_class_kgps.sum() == pytest.approx(0.3)


def test_odeint_and_solve_ivp_agree():
    lay = load_layout(ROOT / "examples/demo_elbow.toml")
    a = solve_flow(lay, MATERIAL)
    b = solve_flow(lay, MATERIAL, method="RK45")
    assert a.pressure_drop_Pa == pytest.approx(b.pressure_drop_Pa, rel=1e-4)
    common, ia, ib = np.intersect1d(a.s_m, b.s_m, return_indices=True)
    assert len(common) > 5
    assert np.allclose(a.u_p_mps[0, ia], b.u_p_mps[0, ib], rtol=1e-4)


@settings(max_examples=8, deadline=None)
@given(defl=st.floats(10.0, 180.0), rd=st.floats(1.0, 10.0))
def test_bend_loss_any_angle(defl, rd):
    lay = make_layout([straight(0.5), bend(defl, rd), straight(0.5)], u=15.0)
    f = solve_flow(lay, MATERIAL)
    rho = f.rho_g_kgpm3[np.argmin(np.abs(f.s_m - 0.5))]
    u = f.gas_mass_flow_kgps / (rho * lay.pipe.area_m2)
    assert f.bend_pressure_drop_Pa[1] == pytest.approx(0.5 * rho * u * u * f.bend_K[1])
    assert f.bend_K[1] > 0


@pytest.mark.parametrize("incl", [0.0, 90.0, 30.0])
@pytest.mark.parametrize("k_sf", [0.0, 1.0])
def test_mixture_momentum_balance(incl, k_sf):
    # summing gas and solids momentum: P0 - P1 = d(m_g v + sum m_i u_i)/A
    #   + int (F_wg + sum F_wp,i) ds + int (eps rho_g + alpha rho_p) g sin ds
    lay = make_layout([straight(8.0, incl)], D=0.08, u=25.0, m_s=0.6, edges=(1e-3, 2e-3, 4e-3), fractions=(0.5, 0.5))
    f = solve_flow(lay, MATERIAL, solids_friction_factor=k_sf, rtol=1e-9, station_spacing_m=0.02)
    A, D, rho_p = lay.pipe.area_m2, lay.pipe.diameter_m, MATERIAL.density_kgpm3
    sin_t = math.sin(math.radians(incl))
    v = f.u_g_interstitial_mps
    flux = f.gas_mass_flow_kgps * v + f.solids_mass_flow_class_kgps @ f.u_p_mps
    wall = f.friction_factor_darcy * f.rho_g_kgpm3 * v * v / (2 * D)
    for i, d in enumerate(f.d_class_m):
        u = f.u_p_mps[i]
        alpha_i = f.solids_mass_flow_class_kgps[i] / (rho_p * u * A)
        ut = terminal_velocity_kunii_levenspiel_mps(d, rho_p, f.rho_g_kgpm3, lay.gas.viscosity_Pas, MATERIAL.sphericity)
        fs = np.array([solids_friction_fanning(u[j], v[j] - u[j], ut[j], 1 - f.alpha_s[j], sin_t, D) for j in range(len(u))])
        wall = wall + k_sf * 2 * fs * rho_p * alpha_i * u * u / D
    weight = ((1 - f.alpha_s) * f.rho_g_kgpm3 + f.alpha_s * rho_p) * G_MPS2 * sin_t
    rhs = (flux[-1] - flux[0]) / A + np.trapezoid(wall + weight, f.s_m)
    assert f.pressure_drop_Pa == pytest.approx(rhs, rel=2e-4)
    assert (flux[-1] - flux[0]) / A > 0.2 * f.pressure_drop_Pa  # the acceleration zone matters here


def test_line_that_runs_out_of_pressure_is_a_regime_error():
    lay = make_layout([straight(300.0), bend(), straight(300.0)], D=0.05, u=25.0, m_s=1.0, P=7e5, at="inlet")
    with pytest.raises(FlowError, match="runs out of pressure") as exc:
        solve_flow(lay, MATERIAL)
    assert isinstance(exc.value, RegimeError)
    assert "raise the inlet pressure" in str(exc.value)


# --------------------------------------------------------------------------- after a bend (assumption 11)
def test_post_bend_impacts_take_their_momentum_from_the_gas():
    """Momentum balance of the post-bend loss: N_inf impacts per particle, each taking dv of its axial
    velocity, in a straight long enough for the particles to regain their speed. The wall took
    m_s N_inf dv per second, which the gas resupplies through drag, so 10 m after the bend, where the
    particles have their speed back (within 0.03 m/s), the extra pressure drop is m_s N_inf dv / A
    within 3 % (further on the lower pressure speeds gas and particles up, a second-order 5 %
    more over 25 m). Three decay lengths after the bend the particles are slower by part of N dv."""
    n_inf, lam, dv = 4.0, 0.3, 0.5
    lay = make_layout([straight(3.0), bend(90.0, 1.5), straight(25.0)], u=25.0, P=2.0e5, m_s=0.3)

    def impacts(d_m, u_gas_mps, deflection_deg):
        assert deflection_deg == 90.0
        n = np.full(np.shape(d_m), n_inf)
        return n, np.full_like(n, lam), np.full_like(n, dv)
    plain = solve_flow(lay, MATERIAL, rtol=1e-8)
    lossy = solve_flow(lay, MATERIAL, rtol=1e-8, post_bend_impacts=impacts)
    s_exit = lay.centreline().s_edges_m[2]
    at = [int(np.argmin(np.abs(f.s_m - (s_exit + 10.0)))) for f in (plain, lossy)]
    extra_Pa = plain.P_Pa[at[0]] - lossy.P_Pa[at[1]]
    assert extra_Pa == pytest.approx(0.3 * n_inf * dv / lay.pipe.area_m2, rel=0.03)
    assert lossy.pressure_drop_Pa - plain.pressure_drop_Pa == pytest.approx(extra_Pa, rel=0.08)
    s = np.array([s_exit + 3 * lam, s_exit + 24.9])
    d = np.full(2, 0.01)
    slow = plain.particle_velocity(d, s) - lossy.particle_velocity(d, s)
    assert 0.25 * n_inf * dv < slow[0] < n_inf * dv    # lost, and partly won back by the drag within 3 lambda
    assert abs(slow[1]) < 0.02 * n_inf * dv             # regained at the end


def test_post_bend_loss_gives_the_cfd_dem_axial_speed_after_a_bend(repo):
    """With the shipped machine functions' post-bend impacts (N_inf, lambda, the excess impacts' mean
    normal velocity; e and mu the DEM's), the 1D mean axial speed over the first metre after the
    fitting cases' bends (R/D 1, 30 and 90 deg, 20 and 35 m/s, 8 bar) is the CFD-DEM's
    (correlations.post_bend.particle.axial_speed_mps: length / residence per passage) within 15 %;
    without the loss it is 12-80 % too fast (the 1D particles re-accelerate as if nothing hit them)."""
    import tomllib

    from predictor.forecast import post_bend_impacts_of
    from predictor.machine_functions import load_machine_functions

    mf = load_machine_functions(repo / "data/machine_functions/gangue_elbow.json")
    mat = load_material(repo / "data/materials/gangue.toml")
    fn = post_bend_impacts_of(mf)
    assert fn is not None
    for u, th in ((20.0, 90.0), (20.0, 30.0), (35.0, 90.0), (35.0, 30.0)):
        lay = make_layout([straight(1.0, 0.0), bend(th, 1.0), straight(1.0)], u=u, P=801325.0, at="outlet",
                          m_s=0.2, edges=(0.005, 0.007, 0.009), fractions=(0.5, 0.5))
        lay = replace(lay, solids=replace(lay.solids, feed_velocity_ratio=0.5))
        s = lay.centreline().s_edges_m[2] + np.linspace(0.0, 1.0, 201)
        for d in (0.006, 0.008):
            want = float(mf.post_bend_axial_speed_mps(np.array([d]), u, th)[0])
            got = []
            for kw in ({}, {"post_bend_impacts": fn}):
                fl = solve_flow(lay, mat, bend_velocity_ratio=mf.velocity_ratio,
                                solids_friction_factor=mat.solids_friction_factor, **kw)
                got.append(1.0 / np.trapezoid(1.0 / fl.particle_velocity(np.full(s.size, d), s), s))
            assert got[1] == pytest.approx(want, rel=0.15), (u, th, d)
            assert got[0] > 1.1 * want, (u, th, d)
