"""The Snakemake sweep (workflows/Snakefile): one job per CFD-DEM case and one fit, cases with a
log are not run again, and the cluster profile names only rules that exist. Dry runs in a
scratch working directory (``snakemake -d``), so nothing is computed."""
from __future__ import annotations

import os
import re
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from workflows.cases import case_names, case_tables, fit_arguments

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = REPO / ".venv" / "bin" / "snakemake"
pytestmark = pytest.mark.skipif(not SNAKEMAKE.is_file(), reason="snakemake is installed by `make setup`")


def dry_run_jobs(workdir: Path, rig: str) -> dict[str, int]:
    """Job counts per rule of a dry run of the sweep of ``rig`` in ``workdir``."""
    r = subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "workflows" / "Snakefile"), "-d", str(workdir),
                        "--config", f"rig={rig}", "-n", "--forcerun", "fit", "--quiet", "rules"],  # the shipped fit exists: plan it anew
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout + r.stderr
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)\s*$", out, re.M) if m.group(1) != "total"}


@pytest.mark.parametrize("rig, n_bend, n_straight", [("gangue_elbow", 4, 2), ("gangue_elbow_3defl", 6, 0)])
def test_one_job_per_case_and_one_fit(tmp_path, rig, n_bend, n_straight):
    cfg = yaml.safe_load((REPO / "workflows" / "config" / f"{rig}.yaml").read_text())
    assert len(cfg["velocities_mps"]) * len(cfg["deflections_deg"]) == n_bend
    n_cases = n_bend + n_straight
    assert len(case_names(cfg)) == n_cases
    jobs = dry_run_jobs(tmp_path, rig)
    assert jobs["cfd_dem_case"] == n_cases and jobs["case_files"] == n_cases
    assert jobs["fit"] == 1 and jobs["report"] == 1


CONFIG = REPO / "workflows" / "config" / "gangue_elbow.yaml"


def test_straight_cases_are_split_where_the_fit_takes_them_as_developed(tmp_path):
    """A straight case is an entry straight of entry_m and a developed one of developed_m, and the fit
    of the sweep leaves out exactly that entry length (fitting fit --developed-from-m)."""
    cfg = yaml.safe_load(CONFIG.read_text())
    sc = cfg["straight_cases"]
    layout, case = case_tables(cfg, "u35_straight", tmp_path)
    assert [s_["kind"] for s_ in layout["segments"]] == ["straight", "straight"]
    assert [s_["length_m"] for s_ in layout["segments"]] == [sc["entry_m"], sc["developed_m"]]
    assert layout["gas"]["superficial_velocity_mps"] == 35.0
    assert fit_arguments(cfg) == f"--developed-from-m {sc['entry_m']:g} --post-bend-particle"
    assert fit_arguments({**cfg, "straight_cases": None, "post_bend_particle": False}) == ""
    # the bend cases' feed straights give the entry laws with the straight cases' entries: same length
    assert cfg["straight_before_m"] == sc["entry_m"]
    with pytest.raises(ValueError, match=f"straight_cases.entry_m = 2.5 m must equal straight_before_m = "
                                         f"{cfg['straight_before_m']:g} m"):
        case_names({**cfg, "straight_cases": {**sc, "entry_m": 2.5}})
    r = subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "workflows" / "Snakefile"), "-d", str(tmp_path),
                        "--config", "rig=gangue_elbow", "-n", "-p", "--forcerun", "fit"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"--developed-from-m {sc['entry_m']:g} --post-bend-particle --out" in r.stdout + r.stderr


def stand_in_case(tmp_path: Path, case_mtime: float, log_mtime: float) -> list[str]:
    """A stand-in case file and log of the sweep's first case in the scratch working directory, with
    these modification times; returns the sweep's case names."""
    names = case_names(yaml.safe_load(CONFIG.read_text()))
    case = tmp_path / "work" / "gangue_elbow" / "cases" / names[0] / "case.toml"
    case.parent.mkdir(parents=True)
    case.write_text("# stand-in\n")
    os.utime(case, (case_mtime, case_mtime))
    run = tmp_path / "work" / "gangue_elbow" / "runs" / names[0]
    run.mkdir(parents=True)
    for name in ("collisions.parquet", "residence.parquet"):
        (run / name).write_bytes(b"")
        os.utime(run / name, (log_mtime, log_mtime))
    return names


def test_a_case_with_its_log_is_not_run_again(tmp_path):
    now = time.time()
    names = stand_in_case(tmp_path, now, now + 5)  # the log is newer than its case file
    jobs = dry_run_jobs(tmp_path, "gangue_elbow")
    assert jobs["cfd_dem_case"] == len(names) - 1
    assert jobs["case_files"] == len(names) - 1


def test_an_edited_sweep_configuration_reruns_the_cases(tmp_path):
    """A case file older than the sweep configuration (e.g. after a change of the DEM settings) is
    made again, and its case run again, even though the log exists."""
    older = CONFIG.stat().st_mtime - 100  # the configuration was edited after the case file was made
    names = stand_in_case(tmp_path, older, older + 50)
    jobs = dry_run_jobs(tmp_path, "gangue_elbow")
    assert jobs["case_files"] == jobs["cfd_dem_case"] == len(names)


def test_cluster_profile_names_existing_rules():
    prof = yaml.safe_load((REPO / "workflows" / "profiles" / "slurm" / "config.yaml").read_text())
    assert prof["executor"] == "slurm"
    rules = set(re.findall(r"^rule (\w+):", (REPO / "workflows" / "Snakefile").read_text(), re.M))
    assert set(prof.get("set-resources", {})) <= rules
    make = (REPO / "Makefile").read_text()
    assert "--keep-going" in make.split("machine-functions: setup", 1)[1].split("\n\n", 1)[0]  # failed cases leave others running


def test_sweep_configuration_is_documented():
    """docs/formats.md section 10: every key of the shipped sweep configurations is in its table, and
    its example is a valid sweep (four bend cases, two straight cases, the fit arguments)."""
    text = (REPO / "docs" / "formats.md").read_text()
    sec = text[text.index("## 10. Sweep configuration"):]
    example = yaml.safe_load(sec.split("```yaml\n")[1].split("```")[0])
    assert len(case_names(example)) == 6
    assert fit_arguments(example) == "--developed-from-m 1 --post-bend-particle"
    table = sec.split("```yaml")[0]
    for rig in ("gangue_elbow", "gangue_elbow_3defl"):
        cfg = yaml.safe_load((REPO / "workflows" / "config" / f"{rig}.yaml").read_text())
        for key in cfg:
            assert f"`{key}`" in table, (rig, key)


def snakemake_dry_run(workdir: Path, *config: str, extra: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    return subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "workflows" / "Snakefile"), "-d", str(workdir),
                           "--config", *config, "-n", "-p", *extra], capture_output=True, text=True, timeout=120)


def test_a_sweep_file_of_ones_own_is_planned_in_its_work_folder(tmp_path):
    """sweep=<yaml> (as workflows/adaptive.py writes one): that file's cases, and the fit and its report
    in the work folder (work=, or work/<file stem>), never in this repository's data/."""
    sweep = tmp_path / "elsewhere" / "my_sweep.yaml"
    sweep.parent.mkdir()
    sweep.write_text(CONFIG.read_text())
    names = case_names(yaml.safe_load(sweep.read_text()))
    work = tmp_path / "w"
    r = snakemake_dry_run(tmp_path, f"sweep={sweep}", f"work={work}", "quiet_cost=1")
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    jobs = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)\s*$", out, re.M) if m.group(1) != "total"}
    assert jobs["case_files"] == jobs["cfd_dem_case"] == len(names) and jobs["fit"] == jobs["report"] == 1
    assert f"cases.py {sweep} {names[0]} --out {work}/cases/{names[0]}" in out
    assert f"--out {work}/machine_functions.json" in out and f"--out {work}/machine_functions_report.png" in out
    assert "data/machine_functions" not in out and not work.exists()        # a dry run writes nothing
    # a relative sweep path is taken from snakemake's working directory; the work folder defaults to its stem
    r = snakemake_dry_run(tmp_path, "sweep=elsewhere/my_sweep.yaml", "quiet_cost=1")
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "--out work/my_sweep/machine_functions.json" in out and "data/machine_functions" not in out
    # mf= puts the fit elsewhere in the work folder (workflows/adaptive.py's refit)
    r = snakemake_dry_run(tmp_path, f"sweep={sweep}", f"work={work}", f"mf={work}/refit/mf.json", "quiet_cost=1")
    assert r.returncode == 0 and f"--out {work}/refit/mf.json" in r.stdout + r.stderr, r.stdout + r.stderr


def test_a_sweep_file_with_a_rig_or_layouts_or_missing_is_refused(tmp_path):
    sweep = tmp_path / "my_sweep.yaml"
    sweep.write_text(CONFIG.read_text())

    def refused(*config: str) -> str:
        r = snakemake_dry_run(tmp_path, *config, "quiet_cost=1")
        assert r.returncode != 0, r.stdout + r.stderr
        return r.stdout + r.stderr                     # snakemake prints the Snakefile's error on stdout

    out = refused(f"sweep={sweep}", "rig=gangue_elbow")
    assert "ValueError" in out and "sweep= cannot be combined with rig=" in out, out
    out = refused(f"sweep={sweep}", f"layouts={REPO / 'examples' / 'gangue_plant_line.toml'}")
    assert "sweep= cannot be combined with layouts=" in out, out
    out = refused(f"sweep={tmp_path / 'missing.yaml'}")
    assert f"cannot read the sweep configuration {tmp_path / 'missing.yaml'}" in out, out
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    out = refused(f"sweep={tmp_path / 'list.yaml'}")
    assert f"{tmp_path / 'list.yaml'} is not a sweep configuration" in out, out


def test_make_passes_sweep_without_the_default_rig():
    """make machine-functions SWEEP=f.yaml passes sweep= (and no default rig=, which the Snakefile would
    refuse); a RIG given beside it is passed, and refused."""
    def config(*args):
        r = subprocess.run(["make", "-n", "--no-print-directory", "machine-functions", *args], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        line = r.stdout.split("workflows/Snakefile", 1)[1].split("\n\n", 1)[0]
        return line.split("--config", 1)[1].split()

    assert config("SWEEP=/s/a.yaml", "WORK=/s/w") == ["sweep=/s/a.yaml", "work=/s/w"]
    assert config("SWEEP=/s/a.yaml", "RIG=other") == ["rig=other", "sweep=/s/a.yaml"]
    assert config() == ["rig=gangue_elbow"]
    assert config("LAYOUTS=a.toml") == ["rig=gangue_elbow", 'layouts="a.toml"']
