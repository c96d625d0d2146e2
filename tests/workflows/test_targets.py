"""Targets in one place (workflows/targets.py): judged from their own figures, carried in the result
JSON as goal / value / met, and quoted in README.md exactly as the JSON gives them."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from workflows import targets as tg

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "bench" / "results"


def test_a_target_is_met_missed_or_not_measured_from_its_value():
    assert tg.target("k", "n", "at_most", 1.0, 0.99, "s")["met"] is True
    assert tg.target("k", "n", "at_most", 1.0, 1.01, "s")["met"] is False
    assert tg.target("k", "n", "at_least", 5e7, 8.6e6, "events/s")["met"] is False
    assert tg.target("k", "n", "at_least", 10.0, 12.1, "x")["met"] is True
    for missing in (None, math.nan, math.inf):
        t = tg.target("k", "n", "at_most", 1.0, missing, "s")
        assert t["met"] is None and t["value"] is None and tg.verdict(t) == "not measured"
    assert tg.target("k", "n", "at_most", 1.0, 2.0, "s")["goal"] == "<= 1 s"
    with pytest.raises(ValueError):
        tg.target("k", "n", "below", 1.0, 2.0, "s")


def test_cfd_dem_goals_are_judged_again_from_measured_and_limit():
    """The file's own `met` is not trusted: a goal recorded as met whose figure is over its limit is missed."""
    r = {"goals": {"coupling_plus_logging_at_most_1.3x_plain_dem": {"target": 1.3, "measured": 1.57, "met": True},
                   "ours_at_least_10x_dpmfoam": {"target": 10.0, "measured": 9.0, "met": True}}}
    got = {t["key"]: t["met"] for t in tg.part_targets("cfd_dem", r)}
    assert got == {"coupling_plus_logging_at_most_1.3x_plain_dem": False, "ours_at_least_10x_dpmfoam": False}


def test_a_skipped_predictor_part_shows_its_targets_as_not_measured():
    ts = tg.part_targets("predictor", {"skipped": "RuntimeError: no numba"})
    assert [t["met"] for t in ts] == [None] * len(tg.PREDICTOR_AIMS)
    assert tg.part_targets("gas", {"runs": []}) is None


def test_validation_targets_use_leave_one_out_when_run():
    r = {"mean_rel_dev_pbr_pct": 4.0, "loo_mean_rel_dev_pbr_pct": 6.0, "mean_rel_dev_dp_pct": 9.0,
         "loo_mean_rel_dev_dp_pct": None}
    b, p = tg.validation_targets(r)
    assert (b["value"], b["met"]) == (6.0, False) and b["basis"].startswith("leave-one-out")
    assert (p["value"], p["met"]) == (9.0, True) and "leave-one-out not run" in p["basis"]


@pytest.mark.parametrize("path", sorted(RESULTS.glob("*.json")), ids=lambda p: p.name)
def test_committed_targets_carry_goal_value_met_consistent_with_their_figures(path):
    d = json.loads(path.read_text())
    ts = d.get("targets")
    if ts is None:
        return
    assert isinstance(ts, list)
    for t in ts:
        assert {"goal", "value", "met", "limit", "sense"} <= set(t)
        again = tg.target(t["key"], t["name"], t["sense"], t["limit"], t["value"], t["unit"], t.get("basis"))
        assert t["met"] == again["met"] and t["goal"] == again["goal"]
    name = path.stem
    if name in tg.PART_TARGETS:   # and they are what the file's own numbers give
        assert ts == tg.part_targets(name, d)


def test_parts_with_targets_have_them_in_their_json():
    for name in ("predictor", "cfd_dem", "validation"):
        d = json.loads((RESULTS / f"{name}.json").read_text())
        assert isinstance(d.get("targets"), list) and d["targets"], name


def test_readme_targets_table_is_what_the_json_gives():
    text = (REPO / "README.md").read_text()
    i, j = text.index(tg.README_BEGIN), text.index(tg.README_END)
    assert text[i:j + len(tg.README_END)] == tg.readme_block(RESULTS)
    block = text[i:j]
    n = len(tg.collect(RESULTS))
    verdicts = [row.split(" | ")[3].split(", **stale**")[0] for row in block.splitlines() if row.endswith("` |")]
    assert len(verdicts) == n and set(verdicts) <= {"met", "**missed**", "not measured"}
    assert "**missed**" in block   # the missed targets are in the table beside the met ones


def test_update_readme_replaces_only_the_table(tmp_path):
    res = tmp_path / "results"
    res.mkdir()
    (res / "x.json").write_text(json.dumps({"targets": [tg.target("a", "thing", "at_most", 1.0, 2.0, "s")]}))
    readme = tmp_path / "README.md"
    readme.write_text(f"before\n{tg.README_BEGIN}\nstale\n{tg.README_END}\nafter\n")
    assert tg.update_readme(readme, res) is True
    text = readme.read_text()
    assert text.startswith("before\n") and text.endswith("\nafter\n") and "stale" not in text
    assert "| thing | <= 1 s | 2 s | **missed** | `bench/results/x.json` |" in text
    assert "0 of 1 targets met, 1 missed." in text
    assert tg.update_readme(readme, res) is False   # idempotent
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="markers"):
        tg.update_readme(readme, res)


def test_rerender_keeps_the_measurements_and_says_so(tmp_path):
    shutil.copy(RESULTS / "predictor.json", tmp_path / "predictor.json")
    d = json.loads((tmp_path / "predictor.json").read_text())
    d["targets"] = {"events_per_s": 5e7, "long_line_1km_runtime_s": 1.0}   # the old form: limits only
    d.pop("targets_rendered", None)
    (tmp_path / "predictor.json").write_text(json.dumps(d))
    assert tg.rerender_json(tmp_path) == ["predictor.json"]
    new = json.loads((tmp_path / "predictor.json").read_text())
    assert {k: v for k, v in new.items() if k not in ("targets", "targets_rendered")} == \
        {k: v for k, v in d.items() if k != "targets"}
    assert [t["value"] for t in new["targets"]][:2] == [d["long_line_1km"]["runtime_s"], d["long_line_1km"]["events_per_s"]]
    assert [t["value"] for t in new["targets"]][2:] == [d["whole_command_1_seed"]["wall_s_median"],
                                                       d["whole_command_5_seeds"]["wall_s_median"],
                                                       d["long_line_1km"]["kernel_events_per_s"],
                                                       d["long_line_1km"]["kernel_over_floor"],
                                                       d["length_linearity"]["max_deviation_from_proportional_pct"]]
    assert "nothing measured again" in new["targets_rendered"]["from"]
    assert tg.rerender_json(tmp_path) == []   # unchanged targets: the file is left alone


def test_a_target_measured_on_other_inputs_is_marked_stale(tmp_path):
    """A result whose provenance records another hash of the shipped machine functions than the
    file's now was measured on other inputs: its row says stale beside the verdict, and the count
    line says how many; a result recording the current hash, or none, is not marked."""
    from predictor.provenance import sha256_file

    t = tg.target("x", "a figure", "at_most", 1.0, 0.5, "%")
    now = sha256_file(tg.REPO / tg.TRACKED_INPUTS["machine_functions"])
    for name, sha in (("old", "0" * 64), ("fresh", now)):
        (tmp_path / f"{name}.json").write_text(json.dumps(
            {"targets": [t], "provenance": {"inputs_sha256": {"machine_functions": sha}}}))
    (tmp_path / "none.json").write_text(json.dumps({"targets": [t], "provenance": {}}))
    items = tg.collect(tmp_path)
    assert [f for f, x in items if x.get("stale_inputs")] == ["old.json"]
    table = tg.render_table(items)
    row = next(line for line in table.splitlines() if "old.json" in line)
    assert "met, **stale** (measured with other machine_functions)" in row
    assert "1 measured on inputs other than the shipped ones" in table
    assert "stale" not in next(line for line in table.splitlines() if "fresh.json" in line)


def test_bench_parts_on_the_gangue_sweep_record_its_inputs():
    """The bench parts that run the sweep's CFD-DEM or its machine functions hash them into their
    provenance, so that a later change of either marks them stale."""
    from workflows.bench import PART_INPUTS

    for part in ("generalization", "bend_model", "interpolation", "closure", "straight_development"):
        assert set(PART_INPUTS[part]) == {"machine_functions", "sweep_config"}
    assert all(set(v) <= set(tg.TRACKED_INPUTS) for v in PART_INPUTS.values())
