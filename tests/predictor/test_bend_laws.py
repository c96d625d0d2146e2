"""Per-bend machine functions from the bend's geometry (predictor/bend_laws.py) in a forecast."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from predictor.bend_laws import segment_machine_functions
from predictor.flow1d import solve_flow
from predictor.layout import parse_layout
from predictor.machine_functions import load_machine_functions
from predictor.material import load_material

REPO = Path(__file__).resolve().parents[2]
MF = REPO / "data" / "machine_functions" / "gangue_elbow.json"


def _layout(rd: float, theta: float = 90.0, u_mps: float = 25.0):
    t = {"format_version": 1, "name": "elbow", "material": str(REPO / "data" / "materials" / "gangue.toml"),
         "pipe": {"diameter_m": 0.05, "roughness_m": 1e-6},
         "gas": {"superficial_velocity_mps": u_mps, "pressure_Pa": 801325.0, "pressure_at": "outlet",
                 "temperature_K": 293.15},
         "solids": {"mass_flow_kgps": 0.2, "feed_velocity_ratio": 0.5,
                    "psd": {"edges_m": [0.005, 0.007, 0.009], "mass_fractions": [0.5, 0.5]}},
         "segments": [{"kind": "straight", "length_m": 1.0}, {"kind": "bend", "deflection_deg": theta,
                                                               "radius_over_D": rd, "plane": "horizontal"},
                      {"kind": "straight", "length_m": 1.0}]}
    return parse_layout(t, "elbow", base_dir=REPO)


def _flow(layout):
    mat = load_material(REPO / "data" / "materials" / "gangue.toml")
    return solve_flow(layout, mat), mat


def test_fitted_keeps_the_file_and_geometric_replaces_only_the_bend_wall_laws():
    mf = load_machine_functions(MF)
    lay = _layout(1.0)
    flow, _ = _flow(lay)
    assert all(m is mf for m in segment_machine_functions(mf, lay, flow, "fitted"))
    seg = segment_machine_functions(mf, lay, flow, "geometric")
    assert seg[0] is mf and seg[2] is mf and seg[1] is not mf
    for key in mf.laws:
        if key != ("bend", "wall"):
            assert seg[1].laws[key] is mf.laws[key]
    with pytest.raises(ValueError, match="bend_model"):
        segment_machine_functions(mf, lay, flow, "other")


def test_geometric_bend_laws_follow_R_over_D():
    """R/D 5 against R/D 1 at 90 deg: more wall impacts per passage, softer ones (predictor.bend_model),
    while the fitted law gives the same for both (it has no R/D)."""
    mf = load_machine_functions(MF)
    d = np.array([0.006, 0.008])
    out = {}
    for rd in (1.0, 5.0):
        lay = _layout(rd)
        flow, _ = _flow(lay)
        m = segment_machine_functions(mf, lay, flow, "geometric")[1]
        law = m.laws[("bend", "wall")].impact_velocity
        p = law.values(25.0, d, 90.0)
        mean = p["median_mps"] * np.exp(0.5 * p["sigma_ln"] ** 2) if law.family == "lognormal" else None
        out[rd] = (m.collisions_per_passage(d, 25.0, 90.0), mean)
    assert np.all(out[5.0][0] > 1.3 * out[1.0][0])
    assert np.all(out[5.0][1] < 0.8 * out[1.0][1])


def test_forecast_with_geometric_bends_runs_and_records_it():
    from predictor.forecast import forecast

    lay = _layout(3.0)
    mat = load_material(REPO / "data" / "materials" / "gangue.toml")
    mf = load_machine_functions(MF)
    with pytest.warns(Warning):
        fc = forecast(lay, mat, mf, n_particles=300, seeds=[0, 1], breakage=True, bend_model="geometric",
                      override_regime=True)
    assert fc.summary["settings"]["bend_model"] == "geometric"
    br = fc.summary["result"]["breakage_rate"]
    assert 0.0 <= (br["mean"] if isinstance(br, dict) else br) <= 1.0


def test_deflection_note_says_which_laws_are_interpolated():
    mf = load_machine_functions(MF)
    fitted = mf.deflection_notes([60.0])
    geometric = mf.deflection_notes([60.0], bend_model="geometric")
    assert "their bend and post-bend laws are interpolated" in fitted[0]
    assert "geometric bend model" in geometric[0] and "their bend particle-particle and post-bend laws" in geometric[0]


def test_bend_particle_laws_scale_with_the_chains_rebound_velocity():
    """At the fitted R/D (1) the bend's particle-particle laws are the file's; at R/D 3 and 5 their
    impact-velocity scale and their rate are the file's times the chain's mean normal wall-impact
    velocity there over the one at R/D 1 (predictor.bend_model, same bend otherwise): the relative
    velocity of the rebounding particles, which sets both (binary collision rate n sigma v_rel).
    The chain's impacts are shallower in wider bends, so the ratio is below 1 and falls with R/D."""
    from predictor.bend_laws import _chain_stats, contact_of

    mf = load_machine_functions(MF)
    d = np.array([0.006, 0.008])
    edges = np.asarray(mf.size_classes_m, float)
    contact, props = contact_of(mf)
    got = {}
    for rd in (1.0, 3.0, 5.0):
        lay = _layout(rd)
        flow, _ = _flow(lay)
        m = segment_machine_functions(mf, lay, flow, "geometric")[1]
        if rd == 1.0:
            assert m.laws[("bend", "particle")] is mf.laws[("bend", "particle")]
            continue
        s0 = float(lay.centreline().s_edges_m[1])
        here = _chain_stats(mf, contact, props, lay.segments[1], 0.05, edges, flow, s0, rd, 1)
        ref = _chain_stats(mf, contact, props, lay.segments[1], 0.05, edges, flow, s0, 1.0, 1)
        ratio = np.array([a.vn_mean_mps / b.vn_mean_mps for a, b in zip(here, ref)])
        old, new = mf.laws[("bend", "particle")], m.laws[("bend", "particle")]
        name = "median_mps" if old.impact_velocity.family == "lognormal" else "scale_mps"
        v_old = old.impact_velocity.values(25.0, d, 90.0)[name]
        v_new = new.impact_velocity.values(25.0, d, 90.0)[name]
        # two classes: the power law in size through the two ratios is exact at their centres
        centres = np.sqrt(edges[:-1] * edges[1:])
        np.testing.assert_allclose(new.impact_velocity.values(25.0, centres, 90.0)[name],
                                   old.impact_velocity.values(25.0, centres, 90.0)[name] * ratio, rtol=1e-9)
        np.testing.assert_allclose(m.collision_rate_per_s("bend", "particle", centres, 25.0, 90.0),
                                   mf.collision_rate_per_s("bend", "particle", centres, 25.0, 90.0) * ratio, rtol=1e-9)
        got[rd] = v_new / v_old
    assert np.all(got[3.0] < 0.9) and np.all(got[5.0] < got[3.0])


def test_chain_passage_time_is_the_cfd_dem_bend_residence():
    """The rebound chain's median passage time through the fitting cases' bends (R/D 1, 30 and 90 deg,
    20 and 35 m/s, at the 1D entry speed of the forecast's flow) against the CFD-DEM's mean bend
    residence per passage (the shipped file's bend wall groups: residence / passages): within 20 %
    (measured 0-16 %), where the 1D flow's own bend residence (the profile u_in eta^(phi/theta)) is
    short of it by at least a fifth in the 90 deg bends: the lead of docs/generalization_by_segment.md."""
    from predictor.bend_laws import contact_of
    from predictor.bend_model import bend_impact_stats
    from predictor.forecast import solve_line_flow

    mf = load_machine_functions(MF)
    contact, props = contact_of(mf)
    for g in mf.groups:
        if (g["segment_kind"], g["collision_kind"]) != ("bend", "wall"):
            continue
        u, th, d = g["u_gas_mps"], g["deflection_deg"], g["d_rep_m"]
        lay = _layout(1.0, th, u)
        flow = solve_line_flow(lay, load_material(REPO / "data" / "materials" / "gangue.toml"), mf)
        s0, s1 = lay.centreline().s_edges_m[1:3]
        v0 = float(flow.particle_velocity(np.array([d]), np.array([s0]))[0])
        st = bend_impact_stats(d, v_entry_mps=v0, D_m=0.05, radius_over_D=1.0, deflection_deg=th, contact=contact,
                               psi_rms_rad=0.02, material=props, n=3000, seed=1)
        cfd = g["residence_time_s"] / g["n_passages"]
        s = np.linspace(s0, s1, 201)
        one_d = np.trapezoid(1.0 / flow.particle_velocity(np.full(s.size, d), s), s)
        assert st.passage_time_median_s == pytest.approx(cfd, rel=0.2), (g["case"], d)
        if th == 90.0:
            assert one_d < 0.8 * cfd, (g["case"], d, one_d, cfd)
