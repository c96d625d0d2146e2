"""Real LIGGGHTS check of the virtual-wall roughness of fix attrition/log (Sommerfeld & Huber
1999): at each wall contact onset the wall is tilted by tan(g1), tan(g2), g ~ N(0, S), and the
particle approaches the tilted wall. The expected onset velocities come from an independent
Monte Carlo of that model in numpy, not from earlier runs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cfd_dem_cases import dem
from predictor.validation import InputError

pytestmark = pytest.mark.slow

KIND, ID, VN, VT = 1, 2, 10, 11
SIGMA_DEG = 10.0


def first_wall_onsets(tmp_path, v_mps, z0_m, seeds=(1, 2, 3, 4), roughness_deg=SIGMA_DEG):
    """400 particles of 2 mm on a 5 mm grid, no gravity, all with velocity v: the first wall
    onset of each, over several roughness seeds."""
    parts = [dem.FreeParticle((-0.0475 + 0.005 * ix, -0.0475 + 0.005 * iy, z0_m), v_mps, d_m=0.002)
             for ix in range(20) for iy in range(20)]
    out = []
    for seed in seeds:
        r = dem.run_validation_deck(tmp_path / f"rough_{seed}", parts, dt_s=1e-6, steps=8000, gravity=False,
                                    roughness_deg=roughness_deg, roughness_seed=seed, plate_half_m=0.06)
        assert r["returncode"] == 0 and r["status"]["finished"]
        ev = r["events"][r["events"][:, KIND] == 0]
        out.append(ev[np.unique(ev[:, ID], return_index=True)[1]])
    return np.concatenate(out), r["status"]


def model_onsets(v_mps, sigma_deg, n=400_000):
    """The tilted-wall model in numpy: onset normal and tangential speed relative to the tilted wall,
    tilts that would not be approached resampled (conditioning on approach)."""
    rng = np.random.default_rng(0)
    v = np.asarray(v_mps, float)
    nrm = np.array([0.0, 0.0, 1.0])
    t1 = v - v.dot(nrm) * nrm
    t1 = t1 / np.linalg.norm(t1) if np.linalg.norm(t1) > 0 else np.array([1.0, 0.0, 0.0])
    t2 = np.cross(nrm, t1)
    s = math.radians(sigma_deg)
    a1, a2 = np.tan(s * rng.standard_normal(n)), np.tan(s * rng.standard_normal(n))
    nv = nrm + a1[:, None] * t1 + a2[:, None] * t2
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    vn = -(nv @ v)
    vn = vn[vn > 0]
    V = np.linalg.norm(v)
    return vn, np.sqrt(np.maximum(V * V - vn * vn, 0.0))


def test_normal_impact_on_rough_wall_gets_the_tilt_distribution(tmp_path):
    """Normal incidence at 2 m/s: onset vn / V = cos(tilt), vt / V = sin(tilt); smooth: vt = 0."""
    v = (0.0, 0.0, -2.0)
    ev, status = first_wall_onsets(tmp_path, v, 0.01)
    assert len(ev) == 1600
    vn_m, vt_m = model_onsets(v, SIGMA_DEG)
    for col, ref in ((VN, vn_m), (VT, vt_m)):
        se = ev[:, col].std() / math.sqrt(len(ev))
        assert abs(ev[:, col].mean() - ref.mean()) < 4 * se, (col, ev[:, col].mean(), ref.mean(), se)
    # speed unchanged by the rotation
    assert np.allclose(np.hypot(ev[:, VN], ev[:, VT]), 2.0, rtol=1e-9)
    assert status["roughness_deg"] == pytest.approx(SIGMA_DEG)
    smooth, _ = first_wall_onsets(tmp_path, v, 0.01, seeds=(1,), roughness_deg=0.0)
    assert np.all(smooth[:, VT] < 1e-12) and np.allclose(smooth[:, VN], 2.0, rtol=1e-12)


def test_glancing_impact_sees_the_shadow_effect(tmp_path):
    """At 5.7 deg to the wall, tilts of 10 deg often face away: resampled, so the mean onset normal
    velocity is well above the smooth wall's V sin(alpha) (Sommerfeld & Huber's shadow effect)."""
    v = (2.0, 0.0, -0.2)
    ev, status = first_wall_onsets(tmp_path, v, 0.0022)
    vn_m, _ = model_onsets(v, SIGMA_DEG)
    se = ev[:, VN].std() / math.sqrt(len(ev))
    assert len(ev) == 1600
    assert abs(ev[:, VN].mean() - vn_m.mean()) < 4 * se
    assert ev[:, VN].mean() > 1.3 * 0.2
    assert status["roughness_resampled"] > 0


def test_roughness_outside_its_range_is_refused():
    with pytest.raises(InputError, match="wall_roughness_deg"):
        dem.DemSettings(wall_roughness_deg=45.0).validate()
    with pytest.raises(InputError, match="log_collisions"):
        dem.DemSettings(wall_roughness_deg=5.0, log_collisions=False).validate()
