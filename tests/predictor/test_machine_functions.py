"""Machine-function loader and samplers."""
from __future__ import annotations

import json

import numpy as np
import pytest

from predictor.machine_functions import load_machine_functions, parse_machine_functions
from predictor.validation import InputError


@pytest.fixture
def demo(repo):
    return json.loads((repo / "data/machine_functions/demo_synthetic.json").read_text())


def test_demo_is_marked_synthetic(repo):
    mf = load_machine_functions(repo / "data/machine_functions/demo_synthetic.json")
    assert mf.synthetic


def test_sampler_matches_distribution(demo):
    mf = parse_machine_functions(demo)
    rng = np.random.default_rng(1)
    d = np.full(200_000, 0.01)
    v = mf.sample_impact_velocity(rng, "bend", "wall", d, 25.0, 60.0)
    dist = mf.impact_velocity("bend", "wall", 0.01, 25.0, 60.0)
    assert np.median(v) == pytest.approx(dist.median(), rel=0.01)
    assert v.mean() == pytest.approx(dist.mean(), rel=0.01)
    w = mf.sample_waiting_time(rng, "straight", "wall", d, 25.0)
    assert 1.0 / w.mean() == pytest.approx(mf.collision_rate_per_s("straight", "wall", 0.01, 25.0), rel=0.01)


@pytest.mark.parametrize("family,params", [("weibull", {"scale_s": 0.1, "shape": 1.7}),
                                           ("gamma", {"shape": 2.5, "scale_s": 0.04})])
def test_waiting_rate_of_other_families(demo, family, params):
    demo["correlations"]["straight"]["wall"]["waiting_time"] = {
        "family": family, "params": {k: {"coef": v} for k, v in params.items()}}
    mf = parse_machine_functions(demo)
    rng = np.random.default_rng(2)
    w = mf.sample_waiting_time(rng, "straight", "wall", np.full(200_000, 0.01), 25.0)
    assert 1.0 / w.mean() == pytest.approx(float(mf.collision_rate_per_s("straight", "wall", 0.01, 25.0)), rel=0.01)


def test_out_of_range_messages(demo):
    mf = parse_machine_functions(demo, "mf.json")
    assert mf.out_of_range(25.0, 0.01, 90.0) == []
    msgs = mf.out_of_range(50.0, 0.02, 90.0)
    assert len(msgs) == 2 and "u_gas_mps" in msgs[0] and "mf.json" in msgs[0]


def test_bad_family_is_an_error(demo):
    demo["correlations"]["bend"]["wall"]["impact_velocity"]["family"] = "cauchy"
    with pytest.raises(InputError, match="family"):
        parse_machine_functions(demo, "mf.json")


def test_bad_json_file(tmp_path):
    p = tmp_path / "mf.json"
    p.write_text("{not json")
    with pytest.raises(InputError, match="valid JSON"):
        load_machine_functions(p)


def test_unknown_version(demo):
    demo["format_version"] = 7
    with pytest.raises(InputError, match="format_version"):
        parse_machine_functions(demo)


def test_post_bend_extrapolation_is_noted_not_warned(repo, tmp_path):
    """Straights after bends longer than the post-bend law was measured on get a note in the summary
    (no warning: the law decays to the straight's own rate), and format-1 files none."""
    import warnings

    from predictor.forecast import EnvelopeWarning, NoisyForecastWarning, forecast
    from predictor.layout import load_layout
    from predictor.material import load_material

    mf = load_machine_functions(repo / "data/machine_functions/gangue_elbow.json")
    assert mf.post_bend_fitted_length_m == (1.0, 1.0)
    assert mf.extrapolation_notes([0.8, 1.0]) == []
    assert "1.5 m" in mf.extrapolation_notes([1.5])[0]
    lay = load_layout(repo / "examples/demo_elbow.toml")   # 1.5 m after the elbow
    mat = load_material(repo / "data/materials/gangue.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", NoisyForecastWarning)   # 200 particles x 2 seeds: not the point here
        warnings.simplefilter("ignore", EnvelopeWarning)        # the rig's 2 bar against the sweep's 8: tested apart
        fc = forecast(lay, mat, mf, n_particles=200, seeds=[0, 1])
    notes = fc.summary["machine_functions"]["extrapolated"]
    # the straight laws are developed ones (format 5): no note on the straights' length; the summary
    # names the entry length. The demo's 60 deg bend lies between the sweep's 30 and 90 deg: noted too
    assert len(notes) == 2 and "post-bend law" in notes[0]
    assert "bends of 60 deg lie between the fitted deflections (30, 90 deg)" in notes[1]
    assert mf.deflection_notes([90.0, 30.0, 31.0, 120.0]) == []   # at a fitted deflection, or outside (a range warning)
    assert fc.summary["machine_functions"]["entry_length_m"] == 1.0
    old = load_machine_functions(repo / "data/machine_functions/demo_synthetic.json")
    assert old.extrapolation_notes([50.0]) == []


def test_straights_longer_than_the_fitted_ones_are_noted(repo):
    """The shipped straight laws come from developed straights (format 5): a straight of any length gets
    no note. A file whose straight wall rate was measured on the 1 m feed straights of a sweep
    (fitted_length_m, formats 1-4) notes a longer straight anywhere in the line, naming both lengths."""
    mf = load_machine_functions(repo / "data/machine_functions/gangue_elbow.json")
    assert mf.straight_developed_from_m == 1.0 and mf.entry_length_m() == 1.0
    assert mf.straight_fitted_length_m == (3.0, 3.0)
    assert mf.extrapolation_notes([], [0.5, 400.0]) == []
    data = json.loads((repo / "data/machine_functions/gangue_elbow.json").read_text())
    data["format_version"] = 4
    del data["correlations"]["straight"]["developed_from_m"]
    data["correlations"]["straight"]["wall"]["fitted_length_m"] = [1.0, 1.0]
    feed = parse_machine_functions(data, "feed")
    assert feed.entry_length_m() is None
    assert feed.extrapolation_notes([], [0.5, 1.0]) == []
    (note,) = feed.extrapolation_notes([], [0.5, 40.0])
    assert "40 m" in note and "up to 1 m" in note
    # the shipped cases have rough walls: the note names the roughness and the developed rate; fitted
    # on smooth-walled cases the note says that their bounces die out into sliding contacts
    assert feed.wall_roughness_deg > 0 and f"wall roughness ({feed.wall_roughness_deg:g} deg" in note
    for c in data["cases"]:
        c["wall_roughness_deg"] = 0.0
        c["wall_roughness_relative"] = 0.0
    smooth = parse_machine_functions(data, "smooth")
    assert smooth.wall_roughness_deg == 0.0
    assert "sliding contacts" in smooth.extrapolation_notes([], [40.0])[0]


def test_shipped_waiting_laws_reproduce_the_count_rates(repo):
    """The long-run rate of every waiting-time law of the fitted gangue file (1 / mean wait) must be
    the CFD-DEM count rate (impacts / residence) of the groups it was fitted on, within the scatter
    of the power-law fit: renewal laws fitted on short, non-stationary passages gave 0.4-6 x that
    count and are replaced by Poisson at the count rate."""
    path = repo / "data/machine_functions/gangue_elbow.json"
    mf = load_machine_functions(path)
    ratios = []
    for g in mf.groups:
        sk, ck = g["segment_kind"], g["collision_kind"]
        if not mf.has(sk, ck):
            continue
        th = g.get("deflection_deg") or 90.0
        rate = float(mf.collision_rate_per_s(sk, ck, g["d_rep_m"], g["u_gas_mps"], th))
        # pp laws are at the reference solids fraction: the count at the group's own local one (its
        # segments') scales linearly
        count = g["rate_per_s"] * (mf.reference_solids_fraction / g["solids_fraction_local"] if ck == "particle" else 1.0)
        ratios.append(rate / count)
    assert len(ratios) >= 20
    assert 0.6 < min(ratios) and max(ratios) < 1.5, (min(ratios), max(ratios))


def test_deflection_curvature_in_power_laws():
    """exp_theta2 bends the deflection dependence: (th/90)^(exp_theta + exp_theta2 ln(th/90));
    0 is the plain power law. Files with it are format 4 (fitting.machine_functions.format_version_of)."""
    import math

    from fitting.machine_functions import format_version_of
    from predictor.machine_functions import PowerLaw, _power_law
    from predictor.validation import Fields

    law = _power_law(Fields({"coef": 2.0, "exp_u": 1.0, "exp_theta": 0.5, "exp_theta2": -0.8}, "t.json"))
    lt = math.log(60.0 / 90.0)
    assert np.isclose(law(20.0, 1e-3, 60.0), 2.0 * 20.0 * math.exp(lt * (0.5 - 0.8 * lt)))
    assert np.isclose(law(20.0, 1e-3, 90.0), 40.0)
    plain = PowerLaw(2.0, exp_u=1.0, exp_theta=0.5)
    assert plain(20.0, 1e-3, 60.0) == 2.0 * 20.0 * (60.0 / 90.0) ** 0.5
    assert format_version_of({"bend": {"wall": {"x": {"coef": 1.0, "exp_theta2": 0.1}}}}) == 4
    assert format_version_of({"bend": {"wall": {"x": {"coef": 1.0}}}}) == 2
    assert format_version_of({"post_bend": {}, "bend": {}}) == 3


def test_misspelled_law_and_unordered_classes_are_refused(repo):
    """A typo in a law's name (collision_per_passage) must not silently drop the law (it moved the demo's
    breakage rate by 0.6 %-points), nor a typo in the post-bend table drop its fitted length; size classes
    must increase."""
    doc = json.loads((repo / "data/machine_functions/gangue_elbow.json").read_text())
    bad = json.loads(json.dumps(doc))
    wall = bad["correlations"]["bend"]["wall"]
    wall["collision_per_passage"] = wall.pop("collisions_per_passage")
    with pytest.raises(InputError) as e:
        parse_machine_functions(bad, "mf.json")
    assert e.value.field == "correlations.bend.wall.collision_per_passage" and "unknown field" in str(e.value)
    bad = json.loads(json.dumps(doc))
    pb = bad["correlations"]["straight"]["post_bend"]
    pb["fitted_lenght_m"] = pb.pop("fitted_length_m")
    with pytest.raises(InputError, match="fitted_lenght_m"):
        parse_machine_functions(bad, "mf.json")
    bad = json.loads(json.dumps(doc))
    bad["size_classes_m"] = sorted(bad["size_classes_m"], reverse=True)
    with pytest.raises(InputError, match="must increase"):
        parse_machine_functions(bad, "mf.json")


def test_post_bend_excess_velocity_law_is_read_and_checked(demo):
    """Format 6: correlations.straight.post_bend.impact_velocity is read as a law in u, d and the
    upstream deflection; it must be in the straight wall law's family and inside the physical bounds
    of an impact-velocity law (mean below min(3 u_gas, 200 m/s)); each refusal names the field."""
    fam = demo["correlations"]["straight"]["wall"]["impact_velocity"]["family"]
    assert fam == "lognormal"
    demo["format_version"] = 6
    law = {"family": "lognormal", "params": {"median_mps": {"coef": 0.05, "exp_u": 1.0, "exp_theta": -0.3},
                                             "sigma_ln": {"coef": 0.5}}}
    demo["correlations"]["straight"]["post_bend"] = {"impacts_per_passage": {"coef": 5.0},
                                                     "decay_length_m": {"coef": 0.3}, "impact_velocity": law}
    mf = parse_machine_functions(demo, "mf6.json")
    p = mf.post_bend_velocity_params(np.array([0.005, 0.008]), 20.0, 45.0)
    np.testing.assert_allclose(p["median_mps"], 0.05 * 20.0 * 0.5 ** -0.3)
    np.testing.assert_allclose(p["sigma_ln"], 0.5)
    law["family"] = "gamma"
    law["params"] = {"shape": {"coef": 2.0}, "scale_mps": {"coef": 0.5}}
    with pytest.raises(InputError, match="post_bend.impact_velocity.family"):
        parse_machine_functions(demo, "mf6.json")
    law["family"] = "lognormal"
    law["params"] = {"median_mps": {"coef": 50.0, "exp_u": 1.0}, "sigma_ln": {"coef": 0.5}}
    with pytest.raises(InputError, match="post_bend.impact_velocity"):
        parse_machine_functions(demo, "mf6.json")
