"""Censor threshold physics: Hertz contact time and the self-consistent v_c = 3 g t_c(v_c)."""
import math

import pytest

from fitting import censoring


def test_hertz_contact_time_known_value():
    # steel ball d = 10 mm on steel at 1 m/s: t_c ~ 40 microseconds (Johnson 1985, ch. 11)
    E = censoring.effective_modulus_Pa(2.1e11, 0.3, 2.1e11, 0.3)
    m = 7850 * math.pi * 0.01 ** 3 / 6
    t = censoring.hertz_contact_time_s(m, 0.005, E, 1.0)
    assert 3.0e-5 < t < 5.0e-5


def test_threshold_is_self_consistent():
    E = censoring.effective_modulus_Pa(5e7, 0.25, 2e11, 0.3)
    m = 2500 * math.pi * 0.002 ** 3 / 6
    v = censoring.censor_threshold_mps(m, 0.001, E)
    assert v == pytest.approx(3 * 9.81 * censoring.hertz_contact_time_s(m, 0.001, E, v), rel=1e-12)


def test_threshold_grows_with_size_and_softness_and_reference_used_without_material():
    v_small, _ = censoring.group_threshold_mps(None, "wall", 1e-3)
    v_big, src = censoring.group_threshold_mps(None, "wall", 1e-2)
    assert v_big > v_small
    assert "reference" in src
    v_stiff, src2 = censoring.group_threshold_mps({"density_kgpm3": 2500.0, "youngs_modulus_Pa": 7e10,
                                                   "poisson_ratio": 0.25}, "wall", 1e-2)
    assert v_stiff < v_big and "metadata" in src2
    assert 0.02 < v_big < 0.2   # conservative reference at d = 10 mm: about 0.06 m/s


def test_bend_pressing_acceleration():
    assert censoring.pressing_acceleration_mps2() == censoring.G_MPS2
    assert censoring.pressing_acceleration_mps2(1.0, 0.5) == censoring.G_MPS2          # v^2/R < g
    assert censoring.pressing_acceleration_mps2(10.0, 0.1) == pytest.approx(1000.0)
    v_g, _ = censoring.group_threshold_mps(None, "wall", 2e-3)
    v_a, _ = censoring.group_threshold_mps(None, "wall", 2e-3, accel_mps2=981.0)
    assert v_a / v_g == pytest.approx(100.0 ** (5.0 / 6.0), rel=1e-9)                # v_c ~ a^(5/6)
