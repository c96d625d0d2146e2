"""Time step limits (cfd_dem_cases.timestep): Rayleigh and Hertz formulas and the refusal."""
from __future__ import annotations

import math

import pytest

from cfd_dem_cases import timestep
from predictor.validation import InputError


def test_rayleigh_time_step_gangue_values():
    """Gangue DEM values (G = 1e10 Pa, nu = 0.25, rho = 2300): R = 3.5 mm gives
    pi R sqrt(rho/G) / (0.1631 nu + 0.8766) = 5.75e-6 s."""
    dt = timestep.rayleigh_time_step_s(0.0035, 2300.0, 1e10, 0.25)
    assert dt == pytest.approx(math.pi * 0.0035 * math.sqrt(2.3e-7) / 0.917375, rel=1e-12)
    assert dt == pytest.approx(5.75e-6, rel=2e-3)
    assert timestep.shear_modulus_Pa(2.5e10, 0.25) == pytest.approx(1e10)


def test_hertz_contact_time_scaling():
    """t_c ~ E*^(-2/5) v^(-1/5): softening E by 100 lengthens contacts by 100^(2/5)."""
    a = timestep.hertz_contact_time_s(1e-3, 5e-3, 2e10, 10.0)
    b = timestep.hertz_contact_time_s(1e-3, 5e-3, 2e8, 10.0)
    c = timestep.hertz_contact_time_s(1e-3, 5e-3, 2e10, 320.0)
    assert b / a == pytest.approx(100 ** 0.4, rel=1e-12)
    assert a / c == pytest.approx(32 ** 0.2, rel=1e-12)


def test_check_time_step_refuses_above_20_percent_of_rayleigh():
    lim = timestep.time_step_limits(0.007, 2300.0, 2.5e10, 0.25, 1.82e11, 0.3, 30.0)
    assert lim["dt_max_s"] == pytest.approx(0.2 * lim["rayleigh_dt_s"])
    ok = timestep.check_time_step(0.99 * lim["dt_max_s"], lim)
    assert ok["steps_per_contact"] > 5
    with pytest.raises(InputError) as exc:
        timestep.check_time_step(1.01 * lim["dt_max_s"], lim, "case.toml", "dem.timestep_s")
    assert "case.toml" in str(exc.value) and "20 % of the Rayleigh limit" in str(exc.value)
    with pytest.raises(InputError):
        timestep.check_time_step(-1.0, lim)
