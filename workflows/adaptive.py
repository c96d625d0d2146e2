"""Adaptive check cases of a sweep derived from the layouts (issue #17, "A sweep derived from the layouts").

After the derived sweep is fitted (workflows/derive.py, workflows/Snakefile), check cases are run
between the fitted points: per bend kind (R/D, deflection, plane, inclination) and per straight
inclination, one case at the geometric mean of every two neighbouring fitted gas velocities, at
that kind's pressure (linear in the gas velocity between the two). The predictor with the fitted
machine functions is compared with each check's CFD-DEM per size class: wall and particle-particle
collisions per particle and the mean normal wall impact velocity; a check passes when every relative
error (predictor / CFD-DEM - 1) is within the tolerance (default 10 %). Failing checks join the
fitted cases, the machine functions are refitted, and new checks are proposed between the new
fitted points, until a round passes or ``--max-cases`` check cases (CFD-DEM runs) are spent.
Checks that passed on an earlier fit are compared again with the final one (predictor only).

Everything runs through the existing Snakefile (never a scheduler of its own):

* round 0: the derived sweep itself (``--config layouts=... work=WORK``, as ``make machine-functions``);
* the check cases: ``WORK/adaptive/checks.yaml`` (the derived sweep configuration with the check
  cases added to ``cases``) as the sweep configuration (``--config sweep=... work=WORK``), with the
  check cases' logs as targets; their runs land beside the sweep's in ``WORK/runs``;
* a refit: ``WORK/adaptive/machine_functions.yaml`` (the fitted cases only) as the sweep
  configuration, target ``all``: fit and report, ``WORK/adaptive/machine_functions.json`` (``mf=``,
  beside, not over, the first fit ``WORK/machine_functions.json``).

The written configurations carry the modification time of ``WORK/sweep.yaml`` (whose settings they
copy) and Snakemake runs with ``--rerun-triggers mtime``: a configuration rewritten with one more case
does not make the cases already run stale.

Results: ``WORK/adaptive_report.json`` (docs/formats.md section 12) and ``WORK/adaptive_report.md``.

    .venv/bin/python -m workflows.adaptive LAYOUT.toml [...] --work DIR [--dry-run] [--max-cases 4]
        [--tolerance 0.1] [--rig gangue_elbow] [--cores 2]

``--dry-run`` derives the sweep, proposes the first round's checks and prints their estimated cost
(workflows/sweep_cost.py); it runs nothing. Only the predictor's statistics run in this process.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEFILE = REPO / "workflows" / "Snakefile"
SNAKEMAKE = REPO / ".venv" / "bin" / "snakemake"
REPORT_FORMAT_VERSION = 1
TOLERANCE = 0.10
MAX_CASES = 4
QUANTITIES = ("wall_collisions_per_particle", "particle_collisions_per_particle", "mean_vn_wall_mps")
_CONDITIONS = ("name", "u_gas_mps", "pressure_Pa")      # what differs between two cases of one kind


# --------------------------------------------------------------------------- proposal
def kind_key(case: dict) -> tuple:
    """A case's kind: every entry but its name, gas velocity and pressure (bend R/D, deflection,
    plane, inclination and straight lengths; or a straight's inclination and lengths)."""
    return tuple(sorted((k, v) for k, v in case.items() if k not in _CONDITIONS))


def _check_name(case: dict, u_mps: float) -> str:
    stem = case["name"].rsplit("_u", 1)[0]
    return f"check_{stem}_u{u_mps:g}".replace(".", "p")


def propose_checks(sweep_cfg: dict, fitted: list[dict] | None = None, done: list[dict] = (),
                   min_gap: float = 0.02) -> list[dict]:
    """Check cases between the fitted points of ``sweep_cfg`` (the dict derive_sweep returns).

    Per kind, one case at the geometric-mean gas velocity (to 0.1 m/s) of every two neighbouring
    fitted velocities, at the pressure interpolated linearly in velocity between them. ``fitted``
    are the fitted cases (default: the sweep's ``cases``), ``done`` the checks already run: no check is
    proposed at a velocity within ``min_gap`` (relative) of a fitted or done case of its kind.
    Pure: reads nothing, writes nothing."""
    fitted = sweep_cfg["cases"] if fitted is None else fitted
    by_kind: dict[tuple, list[dict]] = {}
    for c in fitted:
        by_kind.setdefault(kind_key(c), []).append(c)
    taken = {}
    for c in [*fitted, *done]:
        taken.setdefault(kind_key(c), []).append(float(c["u_gas_mps"]))
    out = []
    for key in sorted(by_kind, key=str):
        cases = sorted(by_kind[key], key=lambda c: float(c["u_gas_mps"]))
        for a, b in zip(cases[:-1], cases[1:]):
            ua, ub = float(a["u_gas_mps"]), float(b["u_gas_mps"])
            u = round(math.sqrt(ua * ub), 1)
            if not ua < u < ub or any(abs(u - t) <= min_gap * u for t in taken[key]):
                continue
            w = (u - ua) / (ub - ua)
            p = round((1 - w) * float(a["pressure_Pa"]) + w * float(b["pressure_Pa"]), 0)
            out.append({**a, "name": _check_name(a, u), "u_gas_mps": u, "pressure_Pa": p})
            taken[key].append(u)
    return out


# --------------------------------------------------------------------------- comparison
def relative_error(predicted: float | None, reference: float | None) -> float | None:
    """predicted / reference - 1; 0 when both are 0, inf when only the reference is 0, None if either is missing."""
    if predicted is None or reference is None:
        return None
    if reference == 0:
        return 0.0 if predicted == 0 else math.inf
    return predicted / reference - 1.0


def compare_classes(predicted: list[dict], cfd_dem: list[dict], tolerance: float = TOLERANCE) -> dict:
    """Predictor against CFD-DEM per size class (rows with ``label`` and the QUANTITIES).

    Returns ``{"classes": [{label, <q>_predictor, <q>_cfd_dem, <q>_error}], "max_abs_error", "passed"}``.
    A missing statistic (None: no complete transit, no impact) fails the check: it cannot be shown to agree."""
    rows, worst, ok = [], 0.0, True
    for p, c in zip(predicted, cfd_dem, strict=True):
        row = {"label": c.get("label", p.get("label"))}
        for q in QUANTITIES:
            e = relative_error(p.get(q), c.get(q))
            row.update({f"{q}_predictor": p.get(q), f"{q}_cfd_dem": c.get(q), f"{q}_error": e})
            if e is None or not abs(e) <= tolerance:
                ok = False
            if e is not None:
                worst = max(worst, abs(e))
        rows.append(row)
    return {"classes": rows, "max_abs_error": worst, "passed": ok and bool(rows)}


# --------------------------------------------------------------------------- the loop
def run_adaptive(sweep_cfg: dict, runner, tolerance: float = TOLERANCE, max_cases: int = MAX_CASES) -> dict:
    """Check, compare, move the failing checks into the fitted set, refit; until a round passes, no
    check is left to propose, or ``max_cases`` check cases ran. ``runner`` (injectable) has
    ``fit(cfg, fitted) -> machine-functions path``, ``run_checks(cfg, fitted, checks) -> {name: CFD-DEM
    class rows}``, ``predict(cfg, case, mf_path) -> predictor class rows`` and
    ``cost_s(cfg, case) -> estimated seconds``. Returns the report (docs/formats.md section 12)."""
    fitted = [dict(c) for c in sweep_cfg["cases"]]
    mf_path = runner.fit(sweep_cfg, fitted)
    checks, done, used, rnd, stop, cfd_dem = [], [], 0, 0, None, {}
    while stop is None:
        rnd += 1
        proposed = propose_checks(sweep_cfg, fitted, done)
        if not proposed:
            stop = "no check case left to propose between the fitted points"
            break
        batch = _affordable(proposed, sweep_cfg, fitted, done, max(0, max_cases - used))
        if not batch:
            stop = f"case budget spent ({max_cases} check cases) with {len(proposed)} proposed checks not run"
            break
        stats = runner.run_checks(sweep_cfg, fitted, batch)
        cfd_dem.update(stats)
        used += len(batch)
        failed = []
        for case in batch:
            cmp = compare_classes(runner.predict(sweep_cfg, case, mf_path), stats[case["name"]], tolerance)
            checks.append({"case": case["name"], "round": rnd, "u_gas_mps": case["u_gas_mps"],
                           "pressure_Pa": case["pressure_Pa"], "kind": case["kind"],
                           "cost_s": runner.cost_s(sweep_cfg, case), "machine_functions": str(mf_path),
                           "moved_to_fit": not cmp["passed"], **cmp})
            done.append(case)
            if not cmp["passed"]:
                failed.append(case)
        if failed:
            joining = _straights_the_fit_needs(failed, fitted, done)
            for c in checks:
                if c["case"] in {j["name"] for j in joining}:
                    c["moved_to_fit"], c["moved_reason"] = True, "the developed straight at a failing bend check's velocity"
            fitted += failed + joining
            mf_path = runner.fit(sweep_cfg, fitted)
        if not failed and len(batch) == len(proposed):
            stop = "every check of the round within the tolerance"
        elif used >= max_cases:
            stop = f"case budget spent ({max_cases} check cases)"
    met = bool(checks) and stop.startswith("every check")
    if not _recheck_with_final_fit(sweep_cfg, runner, checks, done, cfd_dem, mf_path, tolerance) and met:
        met, stop = False, stop + "; a check passed on an earlier fit misses it with the final fit"
    return {"format_version": REPORT_FORMAT_VERSION, "tolerance": tolerance, "max_cases": max_cases,
            "quantities": list(QUANTITIES), "check_cases_run": used, "rounds": rnd,
            "tolerance_met": met, "stop_reason": stop, "fitted_cases": [c["name"] for c in fitted],
            "machine_functions": str(mf_path), "checks": checks,
            "check_cost_s": sum(c["cost_s"] for c in checks)}


def _affordable(proposed: list[dict], cfg: dict, fitted: list[dict], done: list[dict], budget: int) -> list[dict]:
    """The round's checks within ``budget``, in their order; where the sweep has straight cases, a bend
    check only together with a straight case at its gas velocity (fitted, run before, or taken into
    this round with it): should the bend check fail and join the fit, the fit needs that straight."""
    if not any(c.get("kind") == "straight" for c in cfg["cases"]):
        return proposed[:budget]
    out: list[dict] = []

    def straight_at(u):
        return any(c.get("kind") == "straight" and float(c["u_gas_mps"]) == u for c in [*fitted, *done, *out])

    for c in proposed:
        if c in out:
            continue
        u = float(c["u_gas_mps"])
        mate = [] if c.get("kind") != "bend" or straight_at(u) else \
            [x for x in proposed if x.get("kind") == "straight" and float(x["u_gas_mps"]) == u][:1]
        if c.get("kind") == "bend" and not straight_at(u) and not mate:
            continue                                  # no straight at this velocity to fit it with
        if len(out) + 1 + len(mate) <= budget:
            out += [c, *mate]
    return out


def _straights_the_fit_needs(failed: list[dict], fitted: list[dict], done: list[dict]) -> list[dict]:
    """Straight checks that join the fit beside failing bend checks, passed or not: the fit counts a
    bend's post-bend wall excess over the developed straight rate at the bend's gas velocity
    (``fitting fit --developed-from-m``), so a bend case needs a straight case at its velocity."""
    need = {float(c["u_gas_mps"]) for c in failed if c.get("kind") == "bend"}
    have = {float(c["u_gas_mps"]) for c in [*fitted, *failed] if c.get("kind") == "straight"}
    names = {c["name"] for c in [*fitted, *failed]}
    return [c for c in done if c.get("kind") == "straight" and c["name"] not in names
            and float(c["u_gas_mps"]) in need - have]


def _recheck_with_final_fit(cfg, runner, checks, done, cfd_dem, mf_path, tolerance) -> bool:
    """Compare the checks that passed on an earlier fit with the final one (their CFD-DEM logs
    exist: predictor only) into ``final_fit``; True if all still pass."""
    ok = True
    cases = {c["name"]: c for c in done}
    for c in checks:
        if c["passed"] and c["machine_functions"] != str(mf_path):
            cmp = compare_classes(runner.predict(cfg, cases[c["case"]], mf_path), cfd_dem[c["case"]], tolerance)
            c["final_fit"] = {"machine_functions": str(mf_path), **cmp}
            ok = ok and cmp["passed"]
    return ok


# --------------------------------------------------------------------------- report
def _fmt(x) -> str:
    return "-" if x is None else ("inf" if x == math.inf else f"{x:+.1%}")


def _passed_text(c: dict) -> str:
    if not c["passed"]:
        return "no (moved to the fit)"
    return "yes (joined the fit: " + c["moved_reason"] + ")" if c.get("moved_reason") else "yes"


def report_markdown(report: dict) -> str:
    """The report as Markdown: the verdict, then one line per check and size class."""
    verdict = "met" if report["tolerance_met"] else "MISSED"
    lines = ["# Adaptive check cases\n",
             f"Tolerance {report['tolerance']:.0%} on {', '.join(report['quantities'])} per size class: "
             f"**{verdict}** ({report['stop_reason']}). {report['check_cases_run']} of at most "
             f"{report['max_cases']} check cases in {report['rounds']} round(s), estimated "
             f"{report['check_cost_s'] / 60:.1f} min. Fitted cases: {', '.join(report['fitted_cases'])}.\n",
             "| round | check | u_gas (m/s) | class | wall coll./particle | pp coll./particle | mean v_n wall | pass | cost (min) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in report["checks"]:
        for r in c["classes"]:
            errs = " | ".join(_fmt(r[f"{q}_error"]) for q in QUANTITIES)
            lines.append(f"| {c['round']} | {c['case']} | {c['u_gas_mps']:g} | {r['label']} | {errs} | "
                         f"{_passed_text(c)} | {c['cost_s'] / 60:.1f} |")
        if "final_fit" in c:
            for r in c["final_fit"]["classes"]:
                errs = " | ".join(_fmt(r[f"{q}_error"]) for q in QUANTITIES)
                lines.append(f"| final fit | {c['case']} | {c['u_gas_mps']:g} | {r['label']} | {errs} | "
                             f"{'yes' if c['final_fit']['passed'] else 'no'} | 0 |")
    return "\n".join(lines) + "\n"


def write_report(report: dict, work: Path) -> tuple[Path, Path]:
    work = Path(work)
    js, md = work / "adaptive_report.json", work / "adaptive_report.md"
    js.write_text(json.dumps(report, indent=1, default=str))
    md.write_text(report_markdown(report))
    return js, md


# --------------------------------------------------------------------------- Snakemake runner
def cfd_dem_class_rows(stats: dict) -> list[dict]:
    """``bench.cfd_dem.log_statistics`` reduced to the compared quantities (mean v_n over straight and bend impacts)."""
    rows = []
    for c in stats["classes"]:
        n_s, n_b = c["wall_impacts_straight"], c["wall_impacts_bend"]
        vs, vb = c["mean_vn_wall_straight_mps"] or 0.0, c["mean_vn_wall_bend_mps"] or 0.0
        rows.append({"label": c["label"], "wall_collisions_per_particle": c["wall_collisions_per_particle"],
                     "particle_collisions_per_particle": c["particle_collisions_per_particle"],
                     "mean_vn_wall_mps": (n_s * vs + n_b * vb) / (n_s + n_b) if n_s + n_b else None})
    return rows


class SnakemakeRunner:
    """Runs the cases and fits through workflows/Snakefile (module docstring); statistics in process."""

    def __init__(self, work: Path, layouts: list[str], rig: str = "gangue_elbow", cores: int = 2,
                 n_particles: int = 10000, seeds=(0, 1, 2, 3, 4)):
        self.work = Path(work).resolve()
        self.layouts, self.rig, self.cores = [str(Path(p).resolve()) for p in layouts], rig, cores
        self.n_particles, self.seeds = n_particles, list(seeds)
        self.adaptive = self.work / "adaptive"

    def _snakemake(self, config: dict, targets: list[str]) -> None:
        cmd = [str(SNAKEMAKE), "-s", str(SNAKEFILE), "-d", str(self.work), "--cores", str(self.cores),
               "--keep-going", "--rerun-triggers", "mtime", "--config", *[f"{k}={v}" for k, v in config.items()],
               "--", *targets]
        print("+", " ".join(cmd), file=sys.stderr, flush=True)
        subprocess.run(cmd, check=True)

    def _config(self, cfg: dict, cases: list[dict], stem: str) -> Path:
        """Write ``adaptive/<stem>.yaml`` (``cfg`` with ``cases``) and return its (absolute) path."""
        self.adaptive.mkdir(parents=True, exist_ok=True)
        path = self.adaptive / f"{stem}.yaml"
        path.write_text(yaml.safe_dump({**cfg, "cases": cases}, sort_keys=True))
        ref = self.work / "sweep.yaml"
        if ref.is_file():
            st = ref.stat()
            os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
        return path

    def fit(self, cfg: dict, fitted: list[dict]) -> Path:
        base = {c["name"] for c in cfg["cases"]}
        if {c["name"] for c in fitted} == base:       # round 0: the derived sweep, as make machine-functions
            self._snakemake({"rig": self.rig, "layouts": " ".join(self.layouts), "work": self.work}, [])
            return self.work / "machine_functions.json"
        mf = self.adaptive / "machine_functions.json"
        self._snakemake({"sweep": self._config(cfg, fitted, "machine_functions"), "work": self.work, "mf": mf}, [])
        return mf

    def run_checks(self, cfg: dict, fitted: list[dict], checks: list[dict]) -> dict:
        from bench.cfd_dem import log_statistics

        sweep = self._config(cfg, [*fitted, *checks], "checks")
        self._snakemake({"sweep": sweep, "work": self.work, "quiet_cost": 1},
                        [f"{self.work}/runs/{c['name']}/collisions.parquet" for c in checks])
        return {c["name"]: cfd_dem_class_rows(log_statistics(self.work / "runs" / c["name"], cfg["edges_m"]))
                for c in checks}

    def predict(self, cfg: dict, case: dict, mf_path: Path) -> list[dict]:
        """The predictor on the check case's layout at the mass flow the CFD-DEM inserted, per size class."""
        from bench.cfd_dem import MATERIAL, _predictor_class_stats
        from workflows.cases import case_tables

        if (REPO / cfg["material"]).resolve() != MATERIAL.resolve():
            # bench.cfd_dem._predictor_class_stats forecasts with that material whatever the layout names
            raise ValueError(f"adaptive checks: the predictor statistics support only {MATERIAL}, "
                             f"not the sweep's material {cfg['material']}")

        layout, _ = case_tables({**cfg, "cases": [case]}, case["name"], self.adaptive)
        layout["solids"]["mass_flow_kgps"] *= cfg["feed_fraction"]
        layout["solids"].setdefault("feed_velocity_ratio", 0.5)
        e = cfg["edges_m"]
        rows = []
        for lo, hi in zip(e[:-1], e[1:]):
            p = _predictor_class_stats(layout, Path(mf_path), lo, hi, self.n_particles, self.seeds)
            rows.append({"label": f"{lo * 1e3:.3g}-{hi * 1e3:.3g} mm", "mean_vn_wall_mps": p["mean_vn_wall_all_mps"],
                         **{q: p[q] for q in QUANTITIES[:2]}})
        return rows

    def cost_s(self, cfg: dict, case: dict) -> float:
        return case_cost_s(cfg, case)


def case_cost_s(cfg: dict, case: dict) -> float:
    """Estimated seconds of one check case (workflows/sweep_cost.py)."""
    _with_workflows_path()
    from workflows.sweep_cost import case_cost, measured_particle_steps_per_s

    return float(case_cost({**cfg, "cases": [case]}, case["name"], measured_particle_steps_per_s()[0])["seconds"])


def _with_workflows_path() -> None:
    # sweep_cost imports ``cases`` as the Snakefile does (workflows/ on sys.path)
    p = str(REPO / "workflows")
    if p not in sys.path:
        sys.path.insert(0, p)


# --------------------------------------------------------------------------- CLI
def dry_run_text(sweep_cfg: dict, max_cases: int, cores: int) -> str:
    """The first round's proposed checks and their estimated cost; runs nothing."""
    _with_workflows_path()
    from workflows.sweep_cost import sweep_cost_text

    proposed = propose_checks(sweep_cfg, sweep_cfg["cases"])
    batch = proposed[:max_cases]
    cfg = {**sweep_cfg, "cases": [*sweep_cfg["cases"], *batch]}
    head = (f"adaptive checks, round 1: {len(proposed)} proposed between the fitted points of "
            f"{len(sweep_cfg['cases'])} sweep cases, {len(batch)} within the budget of {max_cases}:")
    body = [f"  {c['name']:<44s} u_gas {c['u_gas_mps']:5.1f} m/s, {c['pressure_Pa']:9.0f} Pa" for c in batch]
    cost = sweep_cost_text(cfg, [c["name"] for c in batch], cores).replace("of the sweep", "of the checks")
    return "\n".join([head, *body, cost]) if batch else head


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("layouts", nargs="+", help="layout TOMLs to forecast (one pipe and material)")
    ap.add_argument("--work", required=True, help="work folder of the sweep (as make machine-functions WORK=)")
    ap.add_argument("--rig", default="gangue_elbow", help="rig config giving the sweep settings (workflows/config)")
    ap.add_argument("--dry-run", action="store_true", help="print the proposed checks and their cost; run nothing")
    ap.add_argument("--max-cases", type=int, default=MAX_CASES, help="check cases (CFD-DEM runs) at most")
    ap.add_argument("--tolerance", type=float, default=TOLERANCE, help="relative error allowed (0.1 = 10 %%)")
    ap.add_argument("--cores", type=int, default=2)
    a = ap.parse_args(argv)
    from workflows.derive import derive_sweep

    base = yaml.safe_load((REPO / "workflows" / "config" / f"{a.rig}.yaml").read_text())
    cfg = derive_sweep(a.layouts, base)
    if a.dry_run:
        print(dry_run_text(cfg, a.max_cases, a.cores))
        return 0
    work = Path(a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    try:
        report = run_adaptive(cfg, SnakemakeRunner(work, a.layouts, a.rig, a.cores), a.tolerance, a.max_cases)
    except subprocess.CalledProcessError as exc:
        print(f"adaptive checks: a Snakemake run failed (exit {exc.returncode}); no report written. The cases "
              f"that finished stay in {work}/runs and are not run again by the next call.", file=sys.stderr)
        return 2
    from predictor.provenance import provenance

    report["provenance"] = provenance("workflows.adaptive", {
        **{f"layout_{i}": Path(p) for i, p in enumerate(a.layouts)},
        "sweep_config": REPO / "workflows" / "config" / f"{a.rig}.yaml"})
    js, md = write_report(report, work)
    print(report_markdown(report))
    print(f"report: {js} and {md}")
    return 0 if report["tolerance_met"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
