"""fix gas/drag: a single particle in a uniform (still) gas reaches the Haider-Levenspiel
terminal velocity; check against an independent force balance (predictor.drag HL
coefficients for phi < 1, fluids.drag.Haider_Levenspiel sphere fit for phi = 1)."""
from __future__ import annotations

import math

import pytest
from scipy.optimize import brentq

from cfd_dem_cases import dem

pytestmark = pytest.mark.slow

RHO_G, MU_G, RHO_P = 1.2, 1.81e-5, 2300.0


def terminal(d, cd_of_re):
    w = (RHO_P - RHO_G) * dem.G_MPS2
    f = lambda u: 0.75 * cd_of_re(RHO_G * u * d / MU_G) * RHO_G * u * u / d - w  # noqa: E731
    return brentq(f, 1e-6, 200.0, xtol=1e-12)


def fall(tmp_path, d, phi, drag_every=1, t_end=6.0, dt=1e-4):
    lo, hi = (-1.0, -1.0, -10.0), (1.0, 1.0, 100.0)
    gas = dem.write_uniform_gas_field(tmp_path / f"gas_{phi}_{drag_every}.npz", lo, hi, (0.0, 0.0, 0.0), RHO_G, MU_G)
    r = dem.run_validation_deck(tmp_path / f"fall_{phi}_{drag_every}", [dem.FreeParticle((0.0, 0.0, 95.0), d_m=d)],
                                dt_s=dt, steps=int(round(t_end / dt)), box_lo=lo, box_hi=hi, plate_z_m=None,
                                gas_npz=gas, sphericity=phi, drag_every=drag_every)
    assert r["returncode"] == 0
    return -r["final"][0, 6]


@pytest.mark.parametrize("phi", [0.85, 0.63])
def test_terminal_velocity_haider_levenspiel(tmp_path, phi):
    from predictor.drag import drag_coefficient_hl

    d = 2e-3
    u_ref = terminal(d, lambda re: float(drag_coefficient_hl(re, phi)))
    assert fall(tmp_path, d, phi) == pytest.approx(u_ref, rel=2e-3)


def test_terminal_velocity_sphere_against_fluids(tmp_path):
    """phi = 1: the sphericity form of HL (used by the fix) against fluids' HL sphere fit
    (0.1806 / 0.6459 / 0.4251 / 6880.95): the two fits differ by 3.4 % in u_t at d = 2 mm."""
    import fluids.drag
    from predictor.drag import drag_coefficient_hl

    d = 2e-3
    u = fall(tmp_path, d, 1.0)
    assert u == pytest.approx(terminal(d, lambda re: float(drag_coefficient_hl(re, 1.0))), rel=2e-3)
    assert u == pytest.approx(terminal(d, fluids.drag.Haider_Levenspiel), rel=0.05)


def test_drag_update_interval_keeps_terminal_velocity(tmp_path):
    """Holding the gas force for 10 steps (N dt << relaxation time) changes nothing."""
    from predictor.drag import drag_coefficient_hl

    d, phi = 2e-3, 0.85
    u_ref = terminal(d, lambda re: float(drag_coefficient_hl(re, phi)))
    assert fall(tmp_path, d, phi, drag_every=10) == pytest.approx(u_ref, rel=2e-3)


def test_pressure_gradient_force(tmp_path):
    """Still gas with dp/dx = -2300 Pa/m, no gravity: a particle at rest accelerates with
    -grad p / rho_p = 1 m/s^2 (drag negligible at these speeds): v = 0.01 m/s after 10 ms."""
    lo, hi = (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)
    gas = dem.write_uniform_gas_field(tmp_path / "gp.npz", lo, hi, (0.0, 0.0, 0.0), RHO_G, MU_G,
                                      grad_p_Papm=(-2300.0, 0.0, 0.0))
    r = dem.run_validation_deck(tmp_path / "gp", [dem.FreeParticle((0.0, 0.0, 0.0), d_m=2e-3)], dt_s=1e-5,
                                steps=1000, box_lo=lo, box_hi=hi, plate_z_m=None, gravity=False, gas_npz=gas,
                                pressure_gradient=True)
    assert r["returncode"] == 0
    assert r["final"][0, 4] == pytest.approx(0.01, rel=2e-3)
    assert abs(r["final"][0, 5]) < 1e-9 and abs(r["final"][0, 6]) < 1e-9


@pytest.mark.parametrize("dispersion", [True, False])
def test_turbulent_dispersion_random_walk(tmp_path, dispersion):
    """Uniform flow U = 5 m/s along x with k = 0.1 m^2/s^2 (sigma_u' = 0.26 m/s), eddy
    lifetime 0.3 k / epsilon = 10 ms, 50 um particles (relaxation ~18 ms), no gravity: with
    the random walk the particles pick up cross-stream velocities of the order of sigma_u'
    (reduced by the finite response), without it they stay exactly on their streamline."""
    import numpy as np

    lo, hi = (-1.0, -1.0, -1.0), (5.0, 1.0, 1.0)
    gas = dem.write_uniform_gas_field(tmp_path / "t.npz", lo, hi, (5.0, 0.0, 0.0), RHO_G, MU_G,
                                      k_m2ps2=0.1, epsilon_m2ps3=3.0)
    parts = [dem.FreeParticle((0.0, y, z), (5.0, 0.0, 0.0), d_m=5e-5)
             for y in np.linspace(-0.3, 0.3, 5) for z in np.linspace(-0.3, 0.3, 5)]
    r = dem.run_validation_deck(tmp_path / f"t{dispersion}", parts, dt_s=1e-4, steps=3000, box_lo=lo, box_hi=hi,
                                plate_z_m=None, gravity=False, gas_npz=gas, dispersion=dispersion)
    assert r["returncode"] == 0
    v = r["final"][:, 4:7]
    if dispersion:
        # first-order response to a velocity correlated over T_e: sigma_p^2 = sigma_u'^2
        # T_e / (T_e + tau_p) (measured 0.157 m/s against 0.162 m/s; 50 samples)
        from predictor.drag import relaxation_time_s

        tau = float(relaxation_time_s(5e-5, 0.26, RHO_P, RHO_G, MU_G, 1.0))
        expected = math.sqrt(2 * 0.1 / 3) * math.sqrt(0.01 / (0.01 + tau))
        assert v[:, 1:].std() == pytest.approx(expected, rel=0.35)
        assert abs(v[:, 0].mean() - 5.0) < 0.15
    else:
        np.testing.assert_allclose(v[:, 1:], 0.0, atol=1e-12)
        np.testing.assert_allclose(v[:, 0], 5.0, rtol=1e-9)
