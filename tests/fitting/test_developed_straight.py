"""Straight laws from developed straights only, entry laws from the feed straights (fitting fit
--developed-from-m, format 5).

Synthetic logs whose feed straights carry a quarter of the true straight rates (particles not yet
settled into the developed motion): bend cases (straight - bend - straight, with post-bend wall
impacts) and straight cases (a 1 m entry straight, then 2 m at the true rates). The fit must give
back the true (developed) straight rates and the true post-bend excess over them."""
from __future__ import annotations

import pytest

from fitting.machine_functions import FitOptions, fit_logs
from fitting.synthetic import SyntheticCase, default_truth, truth_value, write_case
from predictor.validation import InputError

FEED_FACTOR = 0.25
ENTRY_M = 1.0


def _at(law, u, d):
    """A fitted power law at gas velocity u (m/s) and size d (m)."""
    return law["coef"] * u ** law["exp_u"] * (d / 1e-3) ** law["exp_d"]


def _truth():
    truth = default_truth()
    truth["post_bend"] = {"impacts_per_passage": (40.0, -0.5, 0.3, -0.4), "decay_length_m": (0.3, 0.0, 0.0, 0.0)}
    return truth


def _bend_logs(root, truth, velocities=(15.0, 30.0)):
    logs = []
    for i, (u, th) in enumerate([(u, th) for th in (45.0, 135.0) for u in velocities]):
        logs.append(write_case(root / f"b{i}", SyntheticCase(name=f"b{i}", u_gas_mps=u, deflection_deg=th,
                                                             particles_per_class=600, truth=truth,
                                                             feed_rate_factor=FEED_FACTOR), seed=40 + i))
    return logs


def _straight_logs(root, truth, velocities=(15.0, 30.0)):
    return [write_case(root / f"s{i}", SyntheticCase(name=f"s{i}", u_gas_mps=u, layout_kind="straight",
                                                     entry_length_m=ENTRY_M, particles_per_class=600, truth=truth,
                                                     feed_rate_factor=FEED_FACTOR), seed=60 + i)
            for i, u in enumerate(velocities)]


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("developed")
    truth = _truth()
    return _bend_logs(root, truth) + _straight_logs(root, truth), truth


@pytest.fixture(scope="module")
def developed_fit(logs):
    paths, truth = logs
    opts = FitOptions(n_boot=100, seed=2, deterministic=True, developed_from_m=ENTRY_M)
    return fit_logs(paths, options=opts, warn=lambda m: None), truth


def test_straight_rates_are_the_developed_ones(developed_fit):
    doc, truth = developed_fit
    straight = doc["correlations"]["straight"]
    for ck in ("wall", "particle"):
        rate = straight[ck]["rate_per_s"]
        for g in doc["groups"]:
            if g["segment_kind"] == "straight" and g["collision_kind"] == ck:
                u, d = g["u_gas_mps"], g["d_rep_m"]
                fitted = _at(rate, u, d)
                assert fitted == pytest.approx(truth_value(truth, "straight", ck, "rate_per_s", u, d), rel=0.1), ck
        assert rate["ci95"]["exp_u"][0] <= truth["straight"][ck]["rate_per_s"][1] <= rate["ci95"]["exp_u"][1], ck
    # only the developed 2 m straights of the straight cases gave them
    assert straight["wall"]["fitted_length_m"] == [2.0, 2.0]
    assert straight["developed_from_m"] == ENTRY_M
    # the post-bend excess impacts carry their own velocity law (format 6)
    assert doc["format_version"] == 6
    assert {g["case"] for g in doc["groups"] if g["segment_kind"] == "straight"} == {"s0", "s1"}
    assert [c["entry_straights"] for c in doc["cases"]] == [[0]] * 6


def test_feed_straights_give_the_entry_laws(developed_fit):
    """The feed straights (the bend cases' first straight, the straight cases' first 1 m) form segment
    kind entry, at the quarter rate they were drawn with and the straight impact velocities."""
    doc, truth = developed_fit
    entry = doc["correlations"]["entry"]
    groups = [g for g in doc["groups"] if g["segment_kind"] == "entry"]
    assert {g["case"] for g in groups} == {"b0", "b1", "b2", "b3", "s0", "s1"}
    for ck in ("wall", "particle"):
        rate = entry[ck]["rate_per_s"]
        for g in groups:
            if g["collision_kind"] == ck:
                u, d = g["u_gas_mps"], g["d_rep_m"]
                fitted = _at(rate, u, d)
                expect = FEED_FACTOR * truth_value(truth, "straight", ck, "rate_per_s", u, d)
                assert fitted == pytest.approx(expect, rel=0.15), ck
    med = entry["wall"]["impact_velocity"]["params"]["median_mps"]
    assert med["ci95"]["exp_u"][0] <= truth["straight"]["wall"]["params"]["median_mps"][1] <= med["ci95"]["exp_u"][1]
    assert entry["wall"]["fitted_length_m"] == [1.0, 2.0]


def test_entry_straights_of_different_lengths_are_warned_about(logs):
    """Here the bend cases' feed straights are 2 m and the straight cases' entries 1 m: the entry rates
    depend on that length in real logs, so the fit says so."""
    paths, _ = logs
    msgs = []
    fit_logs(paths, options=FitOptions(n_boot=10, deterministic=True, developed_from_m=ENTRY_M), warn=msgs.append)
    assert any("entry straights have different lengths (1, 2 m)" in m for m in msgs)


def test_post_bend_excess_is_counted_over_the_developed_rate(developed_fit):
    """The bend cases' post-bend straights run at the true rate plus the post-bend impacts; their
    excess over the developed rate (of the straight case at the same velocity) is the truth."""
    doc, truth = developed_fit
    n_true = truth["post_bend"]["impacts_per_passage"]
    assert doc["post_bend"]
    for r in doc["post_bend"]:
        expect = (n_true[0] * r["u_gas_mps"] ** n_true[1] * (r["d_rep_m"] / 1e-3) ** n_true[2]
                  * (r["deflection_deg"] / 90) ** n_true[3])
        assert r["impacts_per_passage"] == pytest.approx(expect, rel=0.1)
        assert r["decay_length_m"] == pytest.approx(0.3, rel=0.15)


def test_without_the_option_the_feed_straights_lower_the_rate(logs):
    """The same logs fitted as before (feed straights included) underestimate the developed rate:
    the reason for the option."""
    paths, truth = logs
    doc = fit_logs(paths, options=FitOptions(n_boot=20, seed=2, deterministic=True), warn=lambda m: None)
    rate = doc["correlations"]["straight"]["wall"]["rate_per_s"]
    u, d = 20.0, 1.5e-3
    fitted = _at(rate, u, d)
    assert fitted < 0.75 * truth_value(truth, "straight", "wall", "rate_per_s", u, d)
    assert "developed_from_m" not in doc["correlations"]["straight"]


def test_bend_cases_alone_are_refused(tmp_path):
    truth = _truth()
    with pytest.raises(InputError, match="no developed straight"):
        fit_logs(_bend_logs(tmp_path, truth, velocities=(15.0,)),
                 options=FitOptions(n_boot=10, developed_from_m=ENTRY_M), warn=lambda m: None)


def test_a_bend_case_at_a_velocity_without_a_straight_case_is_refused(tmp_path):
    truth = _truth()
    paths = _bend_logs(tmp_path, truth, velocities=(30.0,)) + _straight_logs(tmp_path, truth, velocities=(15.0,))
    with pytest.raises(InputError, match="at this gas velocity") as exc:
        fit_logs(paths, options=FitOptions(n_boot=10, developed_from_m=ENTRY_M), warn=lambda m: None)
    assert exc.value.field == "u_gas_mps"


def test_predictor_reads_the_developed_straight_laws(developed_fit):
    """Format 5: the predictor knows the straight laws are developed, so a long straight gets no
    note that its rate was measured on short feed straights."""
    from predictor.machine_functions import parse_machine_functions

    doc, _ = developed_fit
    mf = parse_machine_functions(doc, "developed.json")
    assert mf.straight_developed_from_m == ENTRY_M
    assert mf.extrapolation_notes([], [500.0]) == []
    doc_old = {**doc, "format_version": 4,
               "correlations": {k: ({kk: vv for kk, vv in v.items() if kk != "developed_from_m"} if k == "straight" else v)
                                for k, v in doc["correlations"].items()}}
    old = parse_machine_functions(doc_old, "feed.json")
    assert old.straight_developed_from_m is None
    assert any("feed" in n for n in old.extrapolation_notes([], [500.0]))


def test_cli_refuses_a_nonpositive_length(tmp_path, capsys):
    from fitting.cli import main

    assert main(["fit", str(tmp_path / "x.parquet"), "--out", str(tmp_path / "mf.json"),
                 "--developed-from-m", "0"]) == 2
    err = capsys.readouterr().err
    assert "--developed-from-m" in err and "(0, 1e4] m" in err
    assert not (tmp_path / "mf.json").exists()
