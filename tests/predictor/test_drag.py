"""Drag coefficient, terminal velocity and relaxation time (predictor.drag)."""
from __future__ import annotations

import numpy as np
import pytest
from fluids.drag import Haider_Levenspiel
from hypothesis import given, settings
from hypothesis import strategies as st

from predictor import drag


@pytest.mark.parametrize("phi, cd", [(0.6, 2.653), (0.7, 1.924), (0.8, 1.255), (0.9, 0.702)])
def test_hl_check_values_at_re_1000(phi, cd):
    # model_reference.md 5.1 check values
    assert drag.drag_coefficient_hl(1000.0, phi) == pytest.approx(cd, abs=6e-4)
    assert drag.drag_coefficient(1000.0, phi) == pytest.approx(cd, abs=6e-4)


def test_hl_coefficients_at_sphere():
    A, B, C, D = drag.haider_levenspiel_coefficients(1.0)
    assert (A, B, C) == pytest.approx((0.1862, 0.6529, 0.4373), abs=2e-4)
    assert D == pytest.approx(7185, rel=1e-3)


def test_sphere_uses_fluids_fit():
    Re = np.array([0.1, 10.0, 1e3, 1e5])
    assert np.allclose(drag.drag_coefficient(Re, 1.0), [Haider_Levenspiel(r) for r in Re])


def test_stokes_limit():
    # 24/Re (1 + A Re^B) -> 24/Re at small Re
    assert drag.drag_coefficient_hl(1e-4, 0.9) * 1e-4 / 24.0 == pytest.approx(1.0, rel=2e-2)


@settings(max_examples=25, deadline=None)
@given(d=st.floats(2e-5, 2e-2), phi=st.floats(0.5, 1.0))
def test_terminal_velocity_force_balance(d, phi):
    rho_p, rho_g, mu = 2300.0, 1.2, 1.81e-5
    ut = drag.terminal_velocity_mps(d, rho_p, rho_g, mu, phi)
    Re = rho_g * ut * d / mu
    cd = float(drag.drag_coefficient(Re, phi))
    assert 0.75 * cd * rho_g * ut ** 2 / d == pytest.approx((rho_p - rho_g) * drag.G_MPS2, rel=1e-8)


@pytest.mark.parametrize("d", [1e-4, 1e-3, 1e-2])
@pytest.mark.parametrize("phi", [0.6, 0.85, 1.0])
def test_kunii_levenspiel_explicit_close_to_implicit(d, phi):
    # the explicit form is a fit of the same data: within ~15 %
    ut = drag.terminal_velocity_mps(d, 2300.0, 1.2, 1.81e-5, phi)
    ukl = float(drag.terminal_velocity_kunii_levenspiel_mps(d, 2300.0, 1.2, 1.81e-5, phi))
    assert ukl == pytest.approx(ut, rel=0.15)


def test_stokes_terminal_velocity_small_particle():
    d, rho_p, rho_g, mu = 1e-5, 2500.0, 1.2, 1.8e-5
    ut = drag.terminal_velocity_mps(d, rho_p, rho_g, mu, 1.0)
    assert ut == pytest.approx((rho_p - rho_g) * drag.G_MPS2 * d ** 2 / (18 * mu), rel=1e-2)


def test_relaxation_times():
    d, rho_p, mu = 1e-5, 2500.0, 1.8e-5
    tau_s = drag.stokes_relaxation_time_s(d, rho_p, mu)
    assert tau_s == pytest.approx(rho_p * d * d / (18 * mu))
    # at tiny slip the finite-Re time tends to the Stokes time
    assert drag.relaxation_time_s(d, 1e-6, rho_p, 1.2, mu, 1.0) == pytest.approx(tau_s, rel=1e-3)
    # terminal velocity = tau g at any Re (force balance)
    ut = drag.terminal_velocity_mps(2e-3, rho_p, 1.2, mu, 0.8)
    tau = drag.relaxation_time_s(2e-3, ut, rho_p, 1.2, mu, 0.8)
    assert tau * drag.G_MPS2 * (rho_p - 1.2) / rho_p == pytest.approx(ut, rel=1e-8)


def test_archimedes():
    assert drag.archimedes_number(1e-3, 2300.0, 1.2, 1.8e-5) == pytest.approx(
        9.80665 * 1e-9 * 1.2 * 2298.8 / 1.8e-5 ** 2)


def test_bad_sphericity():
    with pytest.raises(ValueError):
        drag.haider_levenspiel_coefficients(1.2)


@pytest.mark.parametrize("d", [1e-4, 1e-3, 1e-2])
def test_sphere_terminal_velocity_matches_fluids(d):
    from fluids.drag import v_terminal

    ut = drag.terminal_velocity_mps(d, 2300.0, 1.2, 1.81e-5, 1.0)
    assert ut == pytest.approx(v_terminal(d, 2300.0, 1.2, 1.81e-5, Method="Haider_Levenspiel"), rel=1e-9)
