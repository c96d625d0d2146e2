"""Grazing travel along a pipe floor in LIGGGHTS (cfd_dem_cases.shape_channel): the experiment
that sets the constant part of the sweep's wall roughness from particle shape."""
import math

import numpy as np
import pytest

from cfd_dem_cases.particle_shape import clump_for_sphericity
from cfd_dem_cases.shape_channel import LAUNCH_DEG, clump_travel, sphere_travel, travel_misfit, travel_stats


def _fake_run(events, x0, x1, vx0, vx1, m=1, duration=0.6):
    dumps = [np.column_stack([np.arange(1, len(x0) * m + 1), np.repeat(x, m), np.zeros((len(x0) * m, 2)),
                              np.repeat(v, m), np.zeros((len(x0) * m, 2))])
             for x, v in ((x0, vx0), (x0, vx0), (x0, vx0), (x0, vx0), (x0, vx0), (x1, vx1))]
    return {"events": np.asarray(events, float).reshape(-1, 16), "dumps": dumps, "duration_s": duration,
            "spheres_per_body": m}


def _event(t, vn, mesh=0):
    e = np.zeros(16)
    e[0], e[6], e[10] = t, mesh, vn
    return e


def test_travel_stats_counts_per_metre_after_the_landing_transient():
    """Two bodies of two spheres travel 3 m and 1 m between the first sixth and the end (4 m): the
    contact before t = duration / 6 is left out, the rest counted against thresholds."""
    ev = [_event(0.05, 2.0), _event(0.2, 0.1), _event(0.3, 0.2), _event(0.4, -0.6, mesh=1), _event(0.5, 0.01)]
    r = travel_stats(_fake_run(ev, np.array([0.0, 0.0]), np.array([3.0, 1.0]), np.array([10.0, 10.0]),
                               np.array([8.0, 9.0]), m=2))
    assert r["contacts_per_m_ge_0.05"] == pytest.approx(3 / 4)
    assert r["contacts_per_m_ge_0.15"] == pytest.approx(2 / 4)
    assert r["contacts_per_m_ge_0.5"] == pytest.approx(1 / 4)
    assert r["vn_mean_ge_0.15_mps"] == pytest.approx(0.4)
    assert r["ceiling_share_ge_0.15"] == pytest.approx(0.5)
    assert r["axial_speed_kept"] == pytest.approx(0.85)
    assert r["distance_per_body_m"] == pytest.approx(2.0)
    assert travel_misfit(r, r) == 0.0


@pytest.mark.slow
def test_a_smooth_sphere_bounces_down_by_its_restitution_then_slides(tmp_path):
    """Smooth wall, no roughness: each floor impact returns the sphere at e = 0.5 of its normal
    speed, and the ballistic hop brings it back at that speed (gravity is symmetric), so the
    normal speeds of a sphere's successive floor contacts fall as 0.5^k from the launch speed
    v sin 3 deg plus the fall from its start (a gap of 0.01 d to 1.26 d: the starts are jittered
    over half the grid spacing); below 0.05 m/s it slides."""
    r = sphere_travel(tmp_path / "s", 0.008, 15.0, 0.2, roughness_deg=0.0, roughness_relative=0.0, n=4)
    ev = r["events"][r["events"][:, 1] == 0]
    one = np.abs(ev[ev[:, 2] == 1][:, 10])
    vn0 = 15.0 * math.sin(math.radians(LAUNCH_DEG))
    assert vn0 < one[0] < math.sqrt(vn0 ** 2 + 2 * 9.81 * 1.26 * 0.008)
    assert one[1] / one[0] == pytest.approx(0.5, rel=0.03)
    assert one[2] / one[1] == pytest.approx(0.5, rel=0.05)
    assert np.all(ev[:, 6] == 0)                         # never reaches the ceiling 50 mm up


@pytest.mark.slow
def test_a_spun_irregular_clump_keeps_striking_the_floor_where_a_sphere_slides(tmp_path):
    """A clump of sphericity 0.85, spun by its first impacts, rocks on its corners: after the
    landing transient it keeps making wall contacts at normal speeds >= 0.15 m/s, where a sphere
    on a wall with only the incidence-proportional roughness (K alpha_in) has come to slide."""
    c = clump_for_sphericity(0.85, 0.008, "elongated")
    rc = travel_stats(clump_travel(tmp_path / "c", c, 15.0, 0.06, n_bodies=9))
    rs = travel_stats(sphere_travel(tmp_path / "s", 0.008, 15.0, 0.06, roughness_deg=0.0, roughness_relative=0.46, n=9))
    assert rc["contacts_per_m_ge_0.15"] > 2.0 * max(rs["contacts_per_m_ge_0.15"], 0.1)
