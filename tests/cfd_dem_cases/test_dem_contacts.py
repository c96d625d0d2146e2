"""Real LIGGGHTS validation of the collision log (fix attrition/log): free fall onto a plate,
restitution, an enduring contact logged once, a head-on pair, and the effect of softening."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cfd_dem_cases import dem

pytestmark = pytest.mark.slow

G = dem.G_MPS2
E_WALL, E_PART = 0.5, 0.55
T, KIND, VN, VT, VZ = 0, 1, 10, 11, 14


def drop(tmp_path, dt=1e-6, steps=500_000, softening=1.0, z0=0.1, d=0.01):
    contact = {"E_p": 2.5e10 / softening, "E_w": 1.82e11 / softening, "e_pw": E_WALL}
    return dem.run_validation_deck(tmp_path / f"drop_{softening:g}", [dem.FreeParticle((0.0, 0.0, z0), d_m=d)],
                                   dt_s=dt, steps=steps, contact=contact)


@pytest.fixture(scope="module")
def dropped(tmp_path_factory):
    return drop(tmp_path_factory.mktemp("drop"))


def test_free_fall_impact_speed_matches_sqrt_2gh(dropped):
    """Onset velocity of the first impact: sqrt(2 g h), h = z0 - r, to better than g dt
    (the velocity of the step, v(n+1/2), alone is off by up to g dt / 2 = 4.9e-6 m/s; moved
    back to the touching instant it matches to rounding)."""
    ev = dropped["events"]
    assert dropped["returncode"] == 0 and dropped["status"]["finished"]
    assert np.all(ev[:, KIND] == 0)
    h = 0.1 - 0.005
    v_ref = math.sqrt(2 * G * h)
    assert abs(ev[0, VN] - v_ref) < G * 1e-6
    assert abs(ev[0, VN] - v_ref) < 1e-9
    assert ev[0, VT] == pytest.approx(0.0, abs=1e-12)
    assert ev[0, T] == pytest.approx(math.sqrt(2 * h / G), abs=1e-9)
    assert ev[0, VZ] == pytest.approx(-ev[0, VN], rel=1e-12)


def test_second_bounce_matches_restitution(dropped):
    """The flight between bounces conserves energy, so v2 / v1 = e (particle-wall 0.5)."""
    ev = dropped["events"]
    assert ev[1, VN] / ev[0, VN] == pytest.approx(E_WALL, rel=0.01)
    # flight time between the first two impacts: 2 e v1 / g
    assert ev[1, T] - ev[0, T] == pytest.approx(2 * E_WALL * ev[0, VN] / G, rel=0.01)


def test_resting_contact_is_logged_once(dropped):
    """Bounces decay geometrically; the final enduring contact is one event and nothing is
    logged while the particle rests on the plate."""
    ev, fin = dropped["events"], dropped["final"]
    assert 3 <= len(ev) < 40
    assert np.all(np.diff(ev[:, VN]) < 0)        # each impact slower than the one before
    t_end = 0.5
    assert ev[-1, T] < t_end - 0.05             # last onset long before the end
    z, v = fin[0, 3], np.linalg.norm(fin[0, 4:7])
    assert z < 0.005 and v < 1e-3                # resting, in contact (overlap > 0)


def test_head_on_pair_logs_set_relative_velocity(tmp_path):
    """Two particles approach along x at 1.5 and -1.0 m/s (no gravity): one event, vn = 2.5."""
    parts = [dem.FreeParticle((-0.02, 0.0, 0.1), (1.5, 0.0, 0.0), d_m=0.01),
             dem.FreeParticle((0.02, 0.0, 0.1), (-1.0, 0.0, 0.0), d_m=0.008)]
    r = dem.run_validation_deck(tmp_path / "pair", parts, dt_s=1e-6, steps=40_000, plate_z_m=None, gravity=False)
    ev = r["events"]
    assert len(ev) == 1 and ev[0, KIND] == 1
    assert ev[0, VN] == pytest.approx(2.5, rel=1e-9)
    assert ev[0, VT] == pytest.approx(0.0, abs=1e-12)
    assert {ev[0, 2], ev[0, 3]} == {1.0, 2.0}
    assert sorted([ev[0, 4], ev[0, 5]]) == [0.008, 0.01]
    # contact point between the surfaces on the line of centres
    gap_time = (0.04 - 0.009) / 2.5
    assert ev[0, T] == pytest.approx(gap_time, abs=1e-9)
    # momentum conserved, relative velocity after the impact -e times before
    fin = r["final"]
    m1, m2 = 0.01 ** 3, 0.008 ** 3
    assert m1 * fin[0, 4] + m2 * fin[1, 4] == pytest.approx(m1 * 1.5 - m2 * 1.0, rel=1e-9)
    assert (fin[1, 4] - fin[0, 4]) / 2.5 == pytest.approx(E_PART, rel=0.01)


def test_softening_changes_impact_velocities_by_about_one_percent(tmp_path):
    """Young's moduli / 100 with a 10x larger dt (the way softening is used): the logged
    impact velocities of the first four bounces change by about 1 % (measured: -0.003 %,
    -1.0 %, -0.3 %, -1.0 %; at equal dt softening alone gives +0.5 %), but a softer contact
    turns into an enduring one earlier: fewer tiny impacts (< 0.05 m/s) are logged (measured
    9 instead of 11 events until rest)."""
    stiff = drop(tmp_path, dt=1e-6, steps=450_000)
    soft = drop(tmp_path, dt=1e-5, steps=45_000, softening=100.0)
    a, b = stiff["events"][:4, VN], soft["events"][:4, VN]
    assert len(soft["events"]) >= 4
    np.testing.assert_allclose(b, a, rtol=0.02)
    assert abs(b[0] - a[0]) < G * 1e-5                 # free fall: only the coarser dt
    fast_stiff = np.sum(stiff["events"][:, VN] > 0.05)
    fast_soft = np.sum(soft["events"][:, VN] > 0.05)
    assert fast_soft == fast_stiff                      # impacts above 5 cm/s: same count
    assert len(soft["events"]) <= len(stiff["events"])


def test_rolling_across_a_segment_junction_is_flagged(tmp_path):
    """A particle set down on a plate made of two segment meshes (junction at x = 0) and
    pushed along x: one onset on mesh 0 (placement), one on mesh 1 when it rolls over the
    junction, flagged crosses_junction, with no normal impact velocity."""
    d = 0.01
    r = dem.run_validation_deck(tmp_path / "junction", [dem.FreeParticle((-0.01, 0.0, d / 2), (0.5, 0.0, 0.0), d_m=d)],
                                dt_s=1e-6, steps=100_000, plate_split_x_m=0.0)
    ev = r["events"]
    assert r["returncode"] == 0
    assert len(ev) == 2
    first, second = ev
    assert first[6] == 0 and first[15] == 0 and first[VN] < 1e-4
    assert second[6] == 1 and second[15] == 1 and second[VN] < 0.01   # residual contact vibration
    assert second[7] == pytest.approx(0.0, abs=1e-3)     # contact point at the junction
    assert r["final"][0, 1] > 0.0                         # it rolled on past the junction


@pytest.mark.slow
def test_head_on_pair_across_two_mpi_ranks_logged_once(tmp_path):
    """The same head-on pair on two MPI ranks split at x = 0, where the particles meet: the
    contact is logged exactly once, with the set relative velocity."""
    parts = [dem.FreeParticle((-0.02, 0.0, 0.1), (1.5, 0.0, 0.0), d_m=0.01),
             dem.FreeParticle((0.02, 0.0, 0.1), (-1.0, 0.0, 0.0), d_m=0.008)]
    r = dem.run_validation_deck(tmp_path / "pair2", parts, dt_s=1e-6, steps=40_000, plate_z_m=None, gravity=False,
                                n_procs=2)
    assert r["returncode"] == 0
    ev = r["events"]
    assert len(ev) == 1 and ev[0, KIND] == 1
    assert ev[0, VN] == pytest.approx(2.5, rel=1e-9)
