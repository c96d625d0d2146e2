"""The shape-travel workflow (workflows/shape_travel.py) and the sweep's wall roughness taken from
the two shape experiments."""
import json

import pytest
import yaml

import workflows.shape_travel as st
from workflows.shape_roughness import RESULT as IMPACTS


def test_the_workflow_refuses_a_work_folder_that_holds_files(tmp_path, monkeypatch):
    """An existing, non-empty --work is refused (exit 2), its files stay, nothing is written."""
    def no_run(*a, **k):
        raise AssertionError("must not run")
    monkeypatch.setattr(st, "run", no_run)
    monkeypatch.setattr(st, "RESULT", tmp_path / "never.json")
    (tmp_path / "mine.txt").write_text("keep")
    assert st.main(["--work", str(tmp_path)]) == 2
    assert st.main(["--bodies", "2"]) == 2
    assert (tmp_path / "mine.txt").read_text() == "keep" and not (tmp_path / "never.json").exists()


def test_the_sweep_roughness_is_the_one_the_shape_experiments_measured():
    """workflows/config/gangue_elbow.yaml carries S0 from the grazing-travel experiment and K from
    the impact experiment (the shipped results, to their printed digits), and the travel
    experiment ran with the impact experiment's K: no value in the sweep is chosen on the schemes."""
    cfg = yaml.safe_load((st.REPO / "workflows" / "config" / "gangue_elbow.yaml").read_text())["dem"]["extra"]
    travel, impacts = json.loads(st.RESULT.read_text()), json.loads(IMPACTS.read_text())
    assert travel["roughness_relative"] == pytest.approx(impacts["relative_eff"], rel=1e-12)
    assert cfg["wall_roughness_relative"] == pytest.approx(impacts["relative_eff"], abs=5e-4)
    assert cfg["wall_roughness_deg"] == pytest.approx(travel["s0_eff_deg"], abs=5e-3)
