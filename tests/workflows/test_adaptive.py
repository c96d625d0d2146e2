"""Adaptive check cases (workflows/adaptive.py): proposals between the fitted points, the comparison's
relative errors, the loop's two stops (all checks pass; the case budget) with a fake runner that
returns synthetic statistics, the Snakefile calls of the real runner (recorded, nothing runs) and
the dry run's cost."""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest
import yaml

from workflows import adaptive
from workflows.adaptive import compare_classes, kind_key, propose_checks, relative_error, run_adaptive

REPO = Path(__file__).resolve().parents[2]
PLANT = REPO / "examples" / "gangue_plant_line.toml"


def _bend(u, p, defl=90.0):
    return {"name": f"bend_rd1_d{defl:g}_horizontal_i0_u{u:g}".replace(".", "p"), "u_gas_mps": u, "pressure_Pa": p,
            "kind": "bend", "radius_over_D": 1.0, "deflection_deg": defl, "plane": "horizontal",
            "inclination_deg": 0.0, "straight_before_m": 1.0, "straight_after_m": 1.0}


def _straight(u, p):
    return {"name": f"straight_i0_u{u:g}".replace(".", "p"), "u_gas_mps": u, "pressure_Pa": p, "kind": "straight",
            "inclination_deg": 0.0, "entry_m": 1.0, "developed_m": 3.0}


def _cfg(cases):
    return {"rig": "derived", "edges_m": [0.005, 0.007, 0.009], "mass_fractions": [0.5, 0.5], "feed_fraction": 0.2,
            "cases": cases}


CASES = [_bend(20.0, 3.3e5), _bend(28.0, 3.1e5), _bend(20.0, 3.2e5, 60.0), _bend(28.0, 3.0e5, 60.0),
         _straight(20.0, 3.5e5), _straight(28.0, 3.0e5)]


def test_checks_lie_between_the_fitted_points_of_each_kind():
    checks = propose_checks(_cfg(CASES), CASES)
    assert len(checks) == 3                                   # one interval per kind
    for c in checks:
        mine = sorted((f for f in CASES if kind_key(f) == kind_key(c)), key=lambda f: f["u_gas_mps"])
        lo, hi = mine[0], mine[-1]
        assert lo["u_gas_mps"] < c["u_gas_mps"] < hi["u_gas_mps"]
        assert c["u_gas_mps"] == pytest.approx(math.sqrt(20.0 * 28.0), abs=0.05)
        assert min(lo["pressure_Pa"], hi["pressure_Pa"]) <= c["pressure_Pa"] <= max(lo["pressure_Pa"], hi["pressure_Pa"])
        assert c["name"].startswith("check_") and c["name"] not in {f["name"] for f in CASES}
    # a kind with one fitted velocity has no interval; a velocity already checked is not proposed again
    assert propose_checks(_cfg(CASES[:1])) == []
    assert propose_checks(_cfg(CASES), CASES, done=checks) == []
    # with a check moved into the fitted set, the next checks lie in the two halves of its interval
    more = propose_checks(_cfg(CASES), [*CASES, checks[0]], done=checks)
    us = sorted(c["u_gas_mps"] for c in more if kind_key(c) == kind_key(checks[0]))
    assert len(us) == 2 and 20.0 < us[0] < checks[0]["u_gas_mps"] < us[1] < 28.0


def _row(label, wall, pp, vn):
    return {"label": label, "wall_collisions_per_particle": wall, "particle_collisions_per_particle": pp,
            "mean_vn_wall_mps": vn}


def test_comparison_errors_are_the_relative_errors_of_the_given_numbers():
    cfd = [_row("5-7 mm", 2.0, 0.4, 5.0), _row("7-9 mm", 3.0, 0.5, 6.0)]
    pred = [_row("5-7 mm", 2.1, 0.42, 4.75), _row("7-9 mm", 3.0, 0.6, 6.3)]
    out = compare_classes(pred, cfd, 0.1)
    a, b = out["classes"]
    assert a["wall_collisions_per_particle_error"] == pytest.approx(0.05)
    assert a["particle_collisions_per_particle_error"] == pytest.approx(0.05)
    assert a["mean_vn_wall_mps_error"] == pytest.approx(-0.05)
    assert b["particle_collisions_per_particle_error"] == pytest.approx(0.2)
    assert a["wall_collisions_per_particle_cfd_dem"] == 2.0 and a["wall_collisions_per_particle_predictor"] == 2.1
    assert out["max_abs_error"] == pytest.approx(0.2) and not out["passed"]
    assert compare_classes(pred, cfd, 0.25)["passed"]
    # a missing CFD-DEM statistic cannot be shown to agree; 0 against 0 agrees, x against 0 does not
    assert not compare_classes([_row("a", 1.0, 0.0, 5.0)], [_row("a", 1.0, None, 5.0)])["passed"]
    assert compare_classes([_row("a", 1.0, 0.0, 5.0)], [_row("a", 1.0, 0.0, 5.0)])["passed"]
    assert relative_error(0.1, 0.0) == math.inf and relative_error(None, 1.0) is None


class FakeRunner:
    """Synthetic statistics: the CFD-DEM is wall 2 u/20, pp 0.5, v_n 0.2 u; the predictor is off by
    ``bias`` (relative) until a case within ``heal_mps`` of the check's velocity has been fitted."""

    def __init__(self, bias: float, heal_mps: float = 0.0):
        self.bias, self.heal_mps, self.fits, self.runs = bias, heal_mps, [], []

    def _truth(self, u):
        return [_row(lab, 2.0 * u / 20.0, 0.5, 0.2 * u) for lab in ("5-7 mm", "7-9 mm")]

    def fit(self, cfg, fitted):
        self.fits.append([c["u_gas_mps"] for c in fitted])
        return Path(f"mf_{len(self.fits)}.json")

    def run_checks(self, cfg, fitted, checks):
        self.runs.append([c["name"] for c in checks])
        return {c["name"]: self._truth(c["u_gas_mps"]) for c in checks}

    def predict(self, cfg, case, mf_path):
        u = case["u_gas_mps"]
        near = any(abs(f - u) <= self.heal_mps for f in self.fits[-1] if f != u) and self.heal_mps > 0
        k = 1.0 if near else 1.0 + self.bias
        return [{**r, "wall_collisions_per_particle": k * r["wall_collisions_per_particle"]} for r in self._truth(u)]

    def cost_s(self, cfg, case):
        return 60.0


def test_loop_stops_when_every_check_passes(tmp_path):
    runner = FakeRunner(bias=0.03)
    rep = run_adaptive(_cfg(CASES), runner, tolerance=0.1, max_cases=4)
    assert rep["tolerance_met"] and rep["rounds"] == 1 and rep["check_cases_run"] == 3
    assert len(runner.fits) == 1 and len(runner.runs) == 1           # no refit when all pass
    assert all(c["passed"] and not c["moved_to_fit"] and c["round"] == 1 for c in rep["checks"])
    assert rep["fitted_cases"] == [c["name"] for c in CASES]
    assert all(r["wall_collisions_per_particle_error"] == pytest.approx(0.03) for c in rep["checks"] for r in c["classes"])
    js, md = adaptive.write_report(rep, tmp_path)
    doc = json.loads(js.read_text())
    assert doc["format_version"] == 1 and len(doc["checks"]) == 3 and doc["check_cost_s"] == 180.0
    assert "**met**" in md.read_text() and "+3.0%" in md.read_text()


def test_loop_stops_at_the_budget_and_the_report_says_the_tolerance_was_missed(tmp_path):
    runner = FakeRunner(bias=0.25)
    rep = run_adaptive(_cfg(CASES), runner, tolerance=0.1, max_cases=4)
    assert not rep["tolerance_met"] and rep["check_cases_run"] == 4 and "budget" in rep["stop_reason"]
    assert [len(r) for r in runner.runs] == [3, 1]                     # round 2 gets what is left of the budget
    assert all(not c["passed"] and c["moved_to_fit"] for c in rep["checks"])
    assert [c["round"] for c in rep["checks"]] == [1, 1, 1, 2]
    assert len(rep["fitted_cases"]) == len(CASES) + 4 and len(runner.fits) == 3      # fit, two refits
    assert rep["checks"][-1]["machine_functions"] == "mf_2.json"      # round 2 compared with the refit
    _, md = adaptive.write_report(rep, tmp_path)
    assert "MISSED" in md.read_text() and "+25.0%" in md.read_text()


def test_loop_passes_once_the_failing_checks_are_fitted():
    # off by 25 % until a case at most 2.5 m/s away is fitted: round 1 fails, round 2's checks pass
    runner = FakeRunner(bias=0.25, heal_mps=2.5)
    rep = run_adaptive(_cfg(CASES[4:]), runner, tolerance=0.1, max_cases=4)
    assert rep["tolerance_met"] and rep["rounds"] == 2 and rep["check_cases_run"] == 3
    assert [c["passed"] for c in rep["checks"]] == [False, True, True]


def test_the_runner_goes_through_the_snakefile(tmp_path, monkeypatch):
    """Round 0 is the derived sweep (layouts=..., work=...); refits and checks give the Snakefile a
    configuration written in the work folder as sweep= (absolute) with work= the work folder, the check
    logs as targets and the refit's file beside the first fit (mf=). Nothing runs."""
    calls = []
    monkeypatch.setattr(adaptive.subprocess, "run", lambda cmd, check: calls.append(cmd))
    monkeypatch.setattr("bench.cfd_dem.log_statistics", lambda run_dir, edges: {"classes": []})
    work = tmp_path / "w"
    work.mkdir()
    (work / "sweep.yaml").write_text("{}")
    r = adaptive.SnakemakeRunner(work, [str(PLANT)])
    cfg = _cfg(CASES)

    def config(cmd):
        return dict(a.split("=", 1) for a in cmd[cmd.index("--config") + 1:cmd.index("--")])

    assert r.fit(cfg, CASES) == work / "machine_functions.json"
    assert config(calls[-1]) == {"rig": "gangue_elbow", "layouts": str(PLANT), "work": str(work)}
    assert "--rerun-triggers" in calls[-1]
    check = propose_checks(cfg, CASES)[0]
    r.run_checks(cfg, CASES, [check])
    c = config(calls[-1])
    assert c == {"sweep": str(work / "adaptive" / "checks.yaml"), "work": str(work), "quiet_cost": "1"}
    written = Path(c["sweep"])
    assert written.is_absolute() and "../" not in c["sweep"]
    assert check["name"] in [x["name"] for x in yaml.safe_load(written.read_text())["cases"]]
    assert calls[-1][-1] == f"{work}/runs/{check['name']}/collisions.parquet"
    assert written.stat().st_mtime_ns == (work / "sweep.yaml").stat().st_mtime_ns   # no stale case
    assert r.fit(cfg, [*CASES, check]) == work / "adaptive" / "machine_functions.json"
    c = config(calls[-1])
    assert c == {"sweep": str(work / "adaptive" / "machine_functions.yaml"), "work": str(work),
                 "mf": str(work / "adaptive" / "machine_functions.json")}
    refit = yaml.safe_load(Path(c["sweep"]).read_text())["cases"]
    assert [x["name"] for x in refit] == [x["name"] for x in [*CASES, check]]
    assert all(c[0].endswith("snakemake") and c[c.index("-s") + 1].endswith("workflows/Snakefile") for c in calls)
    assert not any(a.startswith("rig=") for c in calls[1:] for a in c)   # the relative-rig hack is gone


def test_dry_run_prints_the_cost_of_the_proposed_checks(tmp_path, capsys):
    work = tmp_path / "w"
    assert adaptive.main([str(PLANT), "--work", str(work), "--dry-run", "--max-cases", "2"]) == 0
    out = capsys.readouterr().out
    assert "3 proposed" in out and "2 within the budget of 2" in out
    assert "estimated cost of the checks (2 CFD-DEM cases" in out and "particle-steps" in out and "total ~" in out
    assert out.count("check_") >= 4 and not work.exists()              # listed and costed; nothing written


def test_a_failed_snakemake_run_is_reported_without_a_report(tmp_path, monkeypatch, capsys):
    def fail(cmd, check):
        raise subprocess.CalledProcessError(1, cmd)

    monkeypatch.setattr(adaptive.subprocess, "run", fail)
    assert adaptive.main([str(PLANT), "--work", str(tmp_path / "w")]) == 2
    assert "Snakemake run failed" in capsys.readouterr().err and not (tmp_path / "w" / "adaptive_report.json").exists()


def test_the_predictor_statistics_refuse_another_material(tmp_path):
    r = adaptive.SnakemakeRunner(tmp_path, [str(PLANT)])
    cfg = {**_cfg(CASES), "material": "data/materials/other.toml"}
    with pytest.raises(ValueError, match="support only"):
        r.predict(cfg, CASES[0], tmp_path / "mf.json")


def test_checks_passed_on_an_earlier_fit_are_compared_with_the_final_one():
    # round 1: the straight's check fails, the bends' pass; the refit makes the bends 30 % off
    class Worse(FakeRunner):
        def predict(self, cfg, case, mf_path):
            rows = super().predict(cfg, case, mf_path)
            off = (case["kind"] == "straight") == (len(self.fits) == 1)
            return [{**r, "mean_vn_wall_mps": r["mean_vn_wall_mps"] * (1.3 if off else 1.0)} for r in rows]

    rep = run_adaptive(_cfg(CASES), Worse(bias=0.0), tolerance=0.1, max_cases=5)
    bends = [c for c in rep["checks"] if c["kind"] == "bend" and c["round"] == 1]
    assert bends and all(c["passed"] and not c["final_fit"]["passed"] for c in bends)
    assert rep["checks"][-1]["round"] == 2 and rep["checks"][-1]["passed"]
    assert not rep["tolerance_met"] and "final fit" in rep["stop_reason"]
    assert "| final fit |" in adaptive.report_markdown(rep) and "+30.0%" in adaptive.report_markdown(rep)
    rep = run_adaptive(_cfg(CASES), FakeRunner(bias=0.25, heal_mps=2.5), tolerance=0.1, max_cases=9)
    assert rep["tolerance_met"] and all("final_fit" not in c or c["final_fit"]["passed"] for c in rep["checks"])


def test_a_passed_straight_check_joins_the_fit_beside_a_failing_bend_check():
    """Found by the first real run (examples/gangue_plant_line.toml): a bend check failed and joined
    the fit, the straight check at its velocity passed and did not, and `fitting fit
    --developed-from-m` refused the bend (its post-bend excess needs the developed straight rate at
    that velocity). The straight check now joins with it, and the report says why."""
    class BendsOff(FakeRunner):
        def predict(self, cfg, case, mf_path):
            rows = super().predict(cfg, case, mf_path)
            k = 1.3 if case["kind"] == "bend" and len(self.fits) == 1 else 1.0
            return [{**r, "wall_collisions_per_particle": k * r["wall_collisions_per_particle"]} for r in rows]

    runner = BendsOff(bias=0.0)
    rep = run_adaptive(_cfg(CASES), runner, tolerance=0.1, max_cases=3)
    moved = {c["case"]: c for c in rep["checks"] if c["moved_to_fit"]}
    straight = next(c for c in rep["checks"] if c["kind"] == "straight")
    assert straight["passed"] and straight["case"] in moved
    assert "developed straight" in straight["moved_reason"]
    assert straight["case"] in rep["fitted_cases"] and len(rep["fitted_cases"]) == len(CASES) + 3
    refit_u = runner.fits[1]
    assert refit_u.count(straight["u_gas_mps"]) == 3                   # both bends and the straight at that velocity


def test_a_bend_check_runs_only_with_a_straight_at_its_velocity():
    """With one case of budget left, a bend check whose velocity has no straight case (fitted, run
    or in the round) is not run alone: should it fail, the fit could not take it."""
    from workflows.adaptive import _affordable

    cfg = _cfg(CASES)
    proposed = propose_checks(cfg)                   # two bend checks and a straight check, one velocity
    assert [c["kind"] for c in _affordable(proposed, cfg, cfg["cases"], [], 1)] == ["straight"]
    two = _affordable(proposed, cfg, cfg["cases"], [], 2)
    assert sorted(c["kind"] for c in two) == ["bend", "straight"]
    assert len(_affordable(proposed, cfg, cfg["cases"], [], 3)) == 3
    no_straights = _cfg(CASES[:4])
    assert len(_affordable(propose_checks(no_straights), no_straights, no_straights["cases"], [], 1)) == 1
