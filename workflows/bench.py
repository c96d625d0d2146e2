"""`make bench`: every stage's cost and error, measured side by side in one run on this machine.

Writes bench/results/{predictor,fitting,gas,cfd_dem,speed_accuracy}.json and draws
docs/speed_accuracy.png (runtime against accuracy, a product feature) and
docs/predictor_scaling.png. A part whose stage cannot run here is recorded as skipped with
the reason, never silently left out.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def machine() -> dict:
    import os

    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def _timed_forecast(layout, material, mf, n, seeds, breakage=True, threads=1):
    """Wall time of one forecast; one thread by default (the cost of the seeds one after the other)."""
    from predictor.forecast import forecast

    t = time.perf_counter()
    fc = forecast(layout, material, mf, n_particles=n, seeds=seeds, breakage=breakage, override_regime=True,
                  threads=threads, quiet=True)
    return fc, time.perf_counter() - t


def _load() -> dict:
    import os

    return {"loadavg_1_5_15_min": [round(x, 2) for x in os.getloadavg()], "cores": os.cpu_count()}


def _predictor_command() -> list[str]:
    """The installed console script beside this interpreter (.venv/bin/predictor), else python -m predictor.cli."""
    exe = Path(sys.executable).with_name("predictor")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "predictor.cli"]


def _whole_command(seeds: int | None, reps: int, extra: tuple[str, ...] = ()) -> dict:
    """Wall time of the whole command `predictor run examples/long_line_1km.toml --particles 10000
    [--seeds N]` as a user runs it (a subprocess: interpreter start, imports, flow, Monte Carlo, every
    output file), into new folders outside the repository; ``seeds`` None: the default (5)."""
    import resource
    import subprocess
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-predictor-run-") as tmp:
        for i in range(reps):
            out = Path(tmp) / f"run{i}"
            cmd = _predictor_command() + ["run", str(REPO / "examples/long_line_1km.toml"), "--particles", "10000",
                                          "--out", str(out), "--quiet", *extra] + ([] if seeds is None else ["--seeds", str(seeds)])
            load = _load()["loadavg_1_5_15_min"]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
            wall = time.perf_counter() - t
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if p.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} exited {p.returncode}: {p.stderr[-2000:]}")
            cost = json.loads((out / "summary.json").read_text())["cost"]
            rows.append({"wall_s": wall, "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
                         "forecast_runtime_s": cost["runtime_s"], "monte_carlo_s": cost["monte_carlo_s"],
                         "collision_events": cost["collision_events"], "threads": cost.get("threads"),
                         "loadavg_1min_before": load[0]})
    walls = sorted(r["wall_s"] for r in rows)
    return {"command": "predictor run examples/long_line_1km.toml --particles 10000"
                       + ("" if seeds is None else f" --seeds {seeds}") + " --out NEW --quiet" + "".join(" " + x for x in extra),
            "seeds": 5 if seeds is None else seeds, "wall_s_median": float(np.median(walls)), "wall_s_min": walls[0],
            "runs": rows}


def _import_time(reps: int) -> dict:
    """`import predictor.cli` in a fresh interpreter: wall time over an empty interpreter's, -X importtime's
    cumulative figure, and which heavy libraries it loads (none, since issue #22)."""
    import subprocess

    def wall(code):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        return time.perf_counter() - t

    empty = sorted(wall("pass") for _ in range(reps))
    cli = sorted(wall("import predictor.cli") for _ in range(reps))
    p = subprocess.run([sys.executable, "-X", "importtime", "-c", "import predictor.cli"], check=True,
                       capture_output=True, text=True)
    cum_us = None
    for line in p.stderr.splitlines():
        parts = [x.strip() for x in line.split("|")]
        if len(parts) == 3 and parts[2] == "predictor.cli":
            cum_us = int(parts[1])
    heavy = ("scipy", "scipy.stats", "matplotlib", "matplotlib.pyplot", "pyvista", "pandas", "pyarrow", "numba", "numpy")
    q = subprocess.run([sys.executable, "-c", "import predictor.cli, sys, json; print(json.dumps([m for m in "
                        f"{list(heavy)!r} if m in sys.modules]))"], check=True, capture_output=True, text=True)
    return {"wall_s_median": float(np.median(cli)), "empty_interpreter_wall_s_median": float(np.median(empty)),
            "import_s": float(np.median(cli) - np.median(empty)),
            "importtime_cumulative_s": None if cum_us is None else cum_us / 1e6,
            "heavy_modules_loaded": json.loads(q.stdout.strip().splitlines()[-1]), "reps": reps}


def _report_time(fc) -> dict:
    """Drawing time of each picture of the forecast ``fc`` (in this process, into a scratch folder):
    report.png, report_3d.png + line.vtm, report.html; the first call of each with its imports, the second warm."""
    import tempfile

    from predictor import report, report_html, scene3d

    out = {}
    with tempfile.TemporaryDirectory(prefix="bench-predictor-report-") as tmp:
        d = Path(tmp)
        own = {"report_png": ("report.png",), "report_3d_png_and_vtm": ("report_3d.png", "line.vtm"),
               "report_html": ("report.html",)}
        steps = (("report_png", lambda: report.draw_report(d / "report.png", fc.stations, fc.flow, fc.summary,
                                                           fc.summary["machine_functions"]["synthetic"], layout=fc.layout)),
                 ("report_3d_png_and_vtm", lambda: scene3d.draw_line_3d(d / "report_3d.png", d / "line.vtm", fc.layout,
                                                                        fc.stations, fc.summary)),
                 ("report_html", lambda: report_html.write_report_html(d / "report.html", fc.summary, d, notes=[])))
        for rep in ("first_s", "warm_s"):
            for name, fn in steps:
                for f in own[name]:   # each step writes its own files anew (report.html embeds the two pictures)
                    (d / f).unlink(missing_ok=True)
                t = time.perf_counter()
                fn()
                out.setdefault(name, {})[rep] = time.perf_counter() - t
    out["all_warm_s"] = sum(v["warm_s"] for v in out.values())
    return out


def bench_predictor(quick: bool = False) -> dict:
    """1 km line with 20 bends at 10,000 particles against the machine's cost floor; lengths 13 m-10 km;
    N 1e2-1e5 with the MC error; seeds side by side; the whole command, its import time and its
    pictures (issue #22)."""
    from predictor.layout import load_layout
    from predictor.machine_functions import load_machine_functions
    from predictor.material import load_material

    load_start = _load()
    reps = 1 if quick else 3
    # the command as a user runs it, first, before this process warms anything (the numba cache is on disk)
    res = {"whole_command_1_seed": _whole_command(1, reps), "whole_command_5_seeds": _whole_command(None, reps),
           # the existing option that leaves the page's interactive 3D view out (every file still written)
           "whole_command_1_seed_no_interactive_3d": _whole_command(1, reps, ("--no-interactive-3d",))}
    res["import_time"] = _import_time(3 if quick else 7)
    material = load_material(REPO / "data/materials/gangue.toml")
    mf = load_machine_functions(REPO / "data/machine_functions/demo_synthetic.json")
    lay_path = REPO / "examples/long_line_1km.toml"
    layout = load_layout(lay_path)
    fc = _bench_1km(res, layout, material, mf)
    fc.summary["provenance"] = {"bench": "predictor"}
    res["report_time"] = _report_time(fc)
    res["long_line_1km_fitted_machine_functions"] = _bench_fitted_1km(material)
    res["seed_threads"] = _bench_seed_threads(layout, material, mf, 2000 if quick else 10000)
    res["length_scaling"], res["length_linearity"] = _bench_length(lay_path, layout, material, mf, quick)
    res.update(_bench_particles(layout, material, mf, quick))
    res["load"] = {"start": load_start, "end": _load(),
                   "note": "os.getloadavg() at the start and end of this part; the machine's other jobs share its "
                           "cores, so wall times above a load of about 1 per core are those of a loaded machine"}
    # issue #22's acceptance goals are among the `targets` that _run_part adds (workflows/targets.py: PREDICTOR_AIMS)
    return res


def _bench_1km(res: dict, layout, material, mf):
    """The 1 km example, one seed, one thread: runtime, kernel events/s and their distance to the floor
    (measured right after, in this process), and the same seed in one thread per core (blocks of
    particles side by side: the same numbers)."""
    from bench.predictor_floor import floor_ns_per_event
    from predictor.forecast import usable_cores

    _timed_forecast(layout, material, mf, 1000, [0])  # warm-up (imports, caches)
    fc, t1 = _timed_forecast(layout, material, mf, 10000, [0])
    floor = floor_ns_per_event()
    kernel_s = float(sum(r.perf.get("kernel_s", 0.0) for r in fc.runs))
    events = fc.summary["cost"]["collision_events"]
    k_ns = 1e9 * kernel_s / events if events else None
    fc_t, t_t = _timed_forecast(layout, material, mf, 10000, [0], threads=None)
    res["long_line_1km"] = {
        "particles": 10000, "runtime_s": t1, "flow_s": fc.summary["cost"]["flow_s"],
        "monte_carlo_s": fc.summary["cost"]["monte_carlo_s"], "collision_events": events,
        "events_per_s": fc.summary["cost"]["events_per_s"], "threads": 1,
        "events_per_s_per_core": fc.summary["cost"]["events_per_s"], "kernel_s": kernel_s,
        "kernel_events_per_s": events / kernel_s if kernel_s > 0 else None, "kernel_ns_per_event": k_ns,
        "kernel_share_of_monte_carlo": kernel_s / fc.summary["cost"]["monte_carlo_s"],
        "floor": floor, "kernel_over_floor": k_ns / floor["floor_ns_per_event"] if k_ns else None,
        "breakage_rate": fc.summary["result"]["breakage_rate"]["mean"],
        "one_seed_all_cores": {"threads": usable_cores(), "runtime_s": t_t,
                               "monte_carlo_s": fc_t.summary["cost"]["monte_carlo_s"],
                               # as JSON: a one-seed band is NaN, and NaN != NaN
                               "same_result": json.dumps(fc_t.summary["result"]) == json.dumps(fc.summary["result"])}}
    return fc


def _bench_fitted_1km(material) -> dict:
    """A 1 km line inside the fitted range of the gangue machine functions (gamma impact velocities,
    post-bend law): the demo elbow section (50 mm, 7-9 mm, 25 m/s) repeated 20 times with 50 m
    straights, in a uniform stand-in flow with the demo's mean velocities: the cost per event of
    fitted laws (a 1 km line at these conditions is not conveyable: the gas would choke)."""
    import tomllib

    from predictor import odba
    from predictor.flow1d import solve_flow
    from predictor.layout import load_layout, parse_layout
    from predictor.machine_functions import load_machine_functions

    mf_fit = load_machine_functions(REPO / "data/machine_functions/gangue_elbow.json")
    demo_path = REPO / "examples/demo_elbow.toml"
    demo = load_layout(demo_path)
    t_demo = tomllib.loads(demo_path.read_text())
    t_demo.pop("material"), t_demo.pop("machine_functions")
    bend = next(s_ for s_ in t_demo["segments"] if s_["kind"] == "bend")
    t_demo["segments"] = [{"kind": "straight", "length_m": 25.0, "inclination_deg": 0.0}]
    for i in range(20):
        t_demo["segments"] += [{**bend, "turn": "left" if i % 2 else "right"}, {"kind": "straight", "length_m": 50.0 if i < 19 else 25.0}]
    lay_fit = parse_layout(t_demo, "demo elbow section x 20 (1 km)")
    flow_fit = uniform_flow(lay_fit, solve_flow(demo, material, bend_velocity_ratio=mf_fit.velocity_ratio))
    odba.run_odba(lay_fit, flow_fit, mf_fit, material, n_particles=200, seed=0)
    t0 = time.perf_counter()
    r = odba.run_odba(lay_fit, flow_fit, mf_fit, material, n_particles=10000, seed=0)
    t_fit = time.perf_counter() - t0
    ev = int(np.sum(r.collisions_total))
    return {"particles": 10000, "runtime_s": t_fit, "collision_events": ev, "events_per_s": ev / t_fit,
            "kernel_s": r.perf.get("kernel_s"), "breakage_rate": r.breakage_rate,
            "machine_functions": "gangue_elbow.json",
            "layout": "demo elbow section (50 mm, 7-9 mm, 25 m/s, R/D 1, 120 deg) x 20 with 50 m straights, uniform stand-in flow"}


def _bench_seed_threads(layout, material, mf, n: int) -> dict:
    """The default 5-seed forecast in one thread and in one thread per core."""
    from predictor.forecast import usable_cores

    _, t_one = _timed_forecast(layout, material, mf, n, [0, 1, 2, 3, 4], threads=1)
    fc5, t_all = _timed_forecast(layout, material, mf, n, [0, 1, 2, 3, 4], threads=None)
    n_cores = min(5, usable_cores())
    return {"particles": n, "seeds": 5, "threads": n_cores, "runtime_1_thread_s": t_one, "runtime_threads_s": t_all,
            "speedup": t_one / t_all, "collision_events": fc5.summary["cost"]["collision_events"],
            "events_per_s_per_core": fc5.summary["cost"]["collision_events"] / (t_all * n_cores)}


def _unit_line(table: dict, n_units: int, unit_m: float):
    """A line of ``n_units`` repeats of a horizontal straight and a horizontal 90 deg bend of the 1 km
    layout's R/D (turning left and right in turn: no fold-back), the straight cut so that one unit
    is ``unit_m`` long: the same composition per metre at every length."""
    from predictor.layout import parse_layout

    t = json.loads(json.dumps(table))
    t.pop("material"), t.pop("machine_functions")
    rd = next(s for s in t["segments"] if s["kind"] == "bend")["radius_over_D"]
    straight = {"kind": "straight", "inclination_deg": 0.0}
    bend = {"kind": "bend", "deflection_deg": 90.0, "radius_over_D": rd, "plane": "horizontal"}
    probe = parse_layout({**t, "segments": [{**bend, "turn": "left"}]}, "bend")
    L_bend = probe.centreline().length_m
    seg = []
    for i in range(n_units):
        seg += [{**straight, "length_m": unit_m - L_bend}, {**bend, "turn": "left" if i % 2 else "right"}]
    return parse_layout({**t, "segments": seg}, f"{n_units} x {unit_m:g} m units")


def _bench_length(lay_path: Path, layout, material, mf, quick: bool) -> tuple[list, dict]:
    """Runtime against line length, 13 m to 10 km, at a fixed composition (repeated 13 m units of a
    straight and a bend of the 1 km layout's R/D, stations every 5 m) in a uniform stand-in flow with the 1 km solution's mean
    velocities (a 10 km pipe is not conveyable at these conditions: the gas would reach sonic speed).
    Linearity is judged without breakage, where the events per metre are the same at every length;
    with breakage the fragments multiply along the line (physics, not cost): runtime per event."""
    import tomllib

    from predictor import flow1d, odba

    table = tomllib.loads(lay_path.read_text())
    ref_flow = flow1d.solve_flow(layout, material)
    unit_m = 13.0
    units = [1, 8, 77] if quick else [1, 8, 77, 770]
    rows = []
    # stations every 5 m at every length (the default spacing depends on the length, and every
    # station is a chunk end); a first run warms this process's caches
    odba.run_odba(_unit_line(table, 1, unit_m), uniform_flow(_unit_line(table, 1, unit_m), ref_flow), mf, material,
                  n_particles=1000, seed=0, station_spacing_m=5.0)
    for n_u in units:
        lay = _unit_line(table, n_u, unit_m)
        fl = uniform_flow(lay, ref_flow)
        row = {"length_m": lay.centreline().length_m, "units": n_u,
               "flow": "uniform stand-in (1 km mean velocities)"}
        for br in (False, True):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                r = odba.run_odba(lay, fl, mf, material, n_particles=10000, seed=0, breakage=br, station_spacing_m=5.0)
                dt = time.perf_counter() - t0
            ev = int(np.sum(r.collisions_total))
            key = "breakage" if br else "no_breakage"
            row[key] = {"runtime_s": dt, "events": ev, "ns_per_event": 1e9 * dt / ev, "kernel_s": r.perf.get("kernel_s"),
                        "runtime_per_km_s": dt / (row["length_m"] / 1e3)}
        rows.append(row)
    ref = min(rows, key=lambda q: abs(math.log(q["length_m"] / 1e3)))
    dev = [100.0 * (q["no_breakage"]["runtime_per_km_s"] / ref["no_breakage"]["runtime_per_km_s"] - 1.0) for q in rows]
    lin = {"reference_length_m": ref["length_m"], "deviation_from_proportional_pct": dev,
           "max_deviation_from_proportional_pct": float(max(abs(x) for x in dev)),
           "runtime_slope_loglog": float(np.polyfit(np.log([q["length_m"] for q in rows]),
                                                    np.log([q["no_breakage"]["runtime_s"] for q in rows]), 1)[0]),
           "with_breakage_ns_per_event": [q["breakage"]["ns_per_event"] for q in rows]}
    return rows, lin


def _bench_particles(layout, material, mf, quick: bool) -> dict:
    """Runtime and Monte Carlo error (spread over seeds) against the particle count on the 1 km line.
    More seeds where they are cheap: the spread of k seeds is itself uncertain by about
    1/sqrt(2(k-1)) (27 % with 8 seeds), so 32 seeds up to N = 1000; the 90 % interval of the standard
    deviation comes from the chi-square distribution with k - 1 degrees of freedom."""
    from scipy.stats import chi2

    ns = [100, 1000, 10000] if quick else [100, 300, 1000, 3000, 10000, 30000, 100000]
    rows = []
    for n in ns:
        n_seeds = 4 if quick else (32 if n <= 1000 else 16 if n <= 3000 else 8)
        fc, dt = _timed_forecast(layout, material, mf, n, list(range(n_seeds)))
        per = np.array(fc.summary["result"]["breakage_rate"]["per_seed"])
        sd, dof = float(per.std(ddof=1)), n_seeds - 1
        ci = [sd * math.sqrt(dof / chi2.ppf(0.95, dof)), sd * math.sqrt(dof / chi2.ppf(0.05, dof))]
        rows.append({"particles": n, "runtime_per_seed_s": dt / n_seeds, "breakage_rate_mean": float(per.mean()),
                     "mc_error_abs": sd, "mc_error_abs_ci90": ci, "seeds": n_seeds})
    out = {"particle_scaling": rows}
    if len(rows) >= 3:
        x = np.log([r["particles"] for r in rows])
        y = np.log([max(r["mc_error_abs"], 1e-300) for r in rows])
        out["mc_error_slope"] = float(np.polyfit(x, y, 1)[0])  # -0.5 expected
        yt = np.log([r["runtime_per_seed_s"] for r in rows[-3:]])
        out["runtime_slope_large_n"] = float(np.polyfit(x[-3:], yt, 1)[0])  # 1 expected (linear in N)
    return out


def uniform_flow(layout, ref):
    """A FlowSolution with the mean gas/particle velocities and solids fraction of ``ref`` everywhere."""
    from predictor.flow1d import FlowSolution

    cl = layout.centreline()
    s = cl.s_edges_m.astype(float)
    n = s.size
    up = ref.u_p_mps.mean(axis=1)
    return FlowSolution(
        s_m=s, segment_index=np.r_[np.arange(len(cl.segments)), len(cl.segments) - 1],
        P_Pa=np.full(n, ref.P_Pa.mean()), rho_g_kgpm3=np.full(n, ref.rho_g_kgpm3.mean()),
        u_g_mps=np.full(n, ref.u_g_mps.mean()), u_g_interstitial_mps=np.full(n, ref.u_g_interstitial_mps.mean()),
        d_class_m=ref.d_class_m, u_p_mps=np.repeat(up[:, None], n, axis=1), alpha_s=np.full(n, ref.alpha_s.mean()),
        pressure_drop_Pa=float("nan"),
        bend_inlet_u_g_mps={i: float(ref.u_g_mps.mean()) for i, g in enumerate(cl.segments) if g.kind == "bend"},
        solids_loading_ratio=ref.solids_loading_ratio)


def draw_charts(results: dict, docs: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = results["machine"]
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    axes = axes.ravel()
    p = results.get("predictor", {})
    ax = axes[0]
    if "particle_scaling" in p:
        rs = p["particle_scaling"]
        err = [100 * r["mc_error_abs"] for r in rs]
        lo_hi = np.array([[e - 100 * r["mc_error_abs_ci90"][0], 100 * r["mc_error_abs_ci90"][1] - e]
                          if "mc_error_abs_ci90" in r else [0.0, 0.0] for e, r in zip(err, rs)]).T
        ax.errorbar([r["runtime_per_seed_s"] for r in rs], err, yerr=lo_hi, fmt="o-", capsize=3)
        ax.set_xscale("log")
        ax.set_yscale("log")
        for r in rs:
            ax.annotate(f"N={r['particles']:g}", (r["runtime_per_seed_s"], 100 * r["mc_error_abs"]), fontsize=7)
        ax.set_xlabel("runtime per seed (s)")
        ax.set_ylabel("Monte Carlo error of breakage rate (% points, 1 sd, 90 % interval)")
        ax.set_title("predictor, 1 km line, 20 bends")
    ax = axes[1]
    c = results.get("cfd_dem_resolution", {})
    if c.get("points"):
        pts = c["points"]
        ax.loglog([q["runtime_s"] for q in pts], [max(q["error"], 1e-6) for q in pts], "s-", color="C1",
                  label="simulated duration: nested windows of one run (same seed; longest = reference)")
        for q in pts:
            ax.annotate(q["label"], (q["runtime_s"], max(q["error"], 1e-6)), fontsize=7)
        if all(q.get("sampling_error") for q in pts):
            ax.loglog([q["runtime_s"] for q in pts], [q["sampling_error"] for q in pts], ":", color="C1",
                      label="duration: each window's own sampling error")
        ts = (c.get("timestep_series") or {}).get("points")
        if ts:
            ax.loglog([q["runtime_s"] for q in ts], [max(q["error"], 1e-6) for q in ts], "^-", color="C2",
                      label="DEM time step, independent runs (dt / 4 = reference)")
            for q in ts:
                ax.annotate(f"{q['label']} ({100 * q['dt_over_rayleigh']:.1f} % Rayleigh)",
                            (q["runtime_s"], max(q["error"], 1e-6)), fontsize=7)
            if all(q.get("noise_of_difference") for q in ts):
                ax.loglog([q["runtime_s"] for q in ts], [q["noise_of_difference"] for q in ts], ":", color="C2",
                          label="time step: expected from sampling noise alone")
        ax.legend(fontsize=7)
        ax.set_xlabel("CFD-DEM runtime (s)")
        ax.set_ylabel("RMS relative error of the log statistics against the reference run")
        ax.set_title("CFD-DEM resolution (finest = reference;\nerrors below the dotted noise lines are sampling noise)", fontsize=10)
    else:
        ax.text(0.5, 0.5, "CFD-DEM resolution sweep: " + c.get("skipped", "not run"), ha="center", va="center",
                wrap=True, fontsize=8, transform=ax.transAxes)
    ax = axes[2]
    v = results.get("predictor_vs_cfd_dem", {})
    if v.get("classes"):
        cl = v["classes"]
        xs = np.arange(len(cl))
        ax.bar(xs - 0.2, [q["cfd_dem_mean_vn_mps"] for q in cl], 0.4, label=f"CFD-DEM ({v['cfd_dem_runtime_s']:.0f} s)")
        ax.bar(xs + 0.2, [q["predictor_mean_vn_mps"] for q in cl], 0.4, label=f"predictor ({v['predictor_runtime_s']:.2f} s)")
        ax.set_xticks(xs, [q["label"] for q in cl], fontsize=7)
        for x, q in zip(xs, cl):
            if "cfd_dem_wall_collisions_per_particle" in q:
                ax.annotate(f"wall collisions/particle\nCFD-DEM {q['cfd_dem_wall_collisions_per_particle']:.1f}\n"
                            f"predictor {q['predictor_wall_collisions_per_particle']:.1f}",
                            (x, 0.05 * max(q["cfd_dem_mean_vn_mps"], 1e-9)), ha="center", fontsize=7, color="white")
        ax.set_ylabel("mean normal impact velocity, all walls (m/s)")
        ax.legend(fontsize=7)
        ax.set_title("generalization (a layout no fit used): predictor against CFD-DEM")
        ax = axes[3]
        has_plain = "predictor_plain_fit_wall_collisions_per_particle" in cl[0]
        bars = [("CFD-DEM", "cfd_dem_"), ("predictor, shipped machine functions", "predictor_")]
        if has_plain:
            bars.append(("predictor, plain fit of the same logs (no entry, developed or post-bend pp laws)",
                         "predictor_plain_fit_"))
        w = 0.8 / len(bars)
        labels = [f"{q['label']}\n{kind}" for kind in ("wall", "particle") for q in cl]
        xs = np.arange(len(labels))
        for j, (name, pre) in enumerate(bars):
            vals = [q[f"{pre}{kind}_collisions_per_particle"] for kind in ("wall", "particle") for q in cl]
            ax.bar(xs + (j - (len(bars) - 1) / 2) * w, vals, w, label=name, color=f"C{j}")
        ax.set_xticks(xs, labels, fontsize=7)
        ax.set_yscale("log")
        top = max(q[f"{pre}{kind}_collisions_per_particle"] for _, pre in bars for kind in ("wall", "particle") for q in cl)
        ax.set_ylim(top=5.0 * top)  # room for the legend above the bars
        ax.set_ylabel("collisions per particle, feed to outlet")
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title("generalization (a layout no fit used): collisions per particle per class")
    else:
        for ax in axes[2:]:
            ax.text(0.5, 0.5, "predictor vs CFD-DEM: " + v.get("skipped", "not run"), ha="center", va="center",
                    wrap=True, fontsize=8, transform=ax.transAxes)
    fig.suptitle(f"Speed against accuracy - measured in one run on {m['cpu']} ({m['cores']} cores)", fontsize=10)
    fig.savefig(docs / "speed_accuracy.png", dpi=110)
    plt.close(fig)

    if "length_scaling" in p:
        _draw_scaling(p, m, docs)


def _draw_scaling(p: dict, m: dict, docs: Path) -> None:
    """docs/predictor_scaling.png: Monte Carlo runtime against line length (repeated units, with and
    without breakage) and against the particle count."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    ls = [r for r in p["length_scaling"] if "no_breakage" in r]
    L = np.array([r["length_m"] for r in ls])
    for key, lab in (("no_breakage", "no breakage"), ("breakage", "with breakage (fragments multiply)")):
        ax[0].loglog(L, [r[key]["runtime_s"] for r in ls], "o-", label=lab)
    if ls:
        ref = min(ls, key=lambda q: abs(math.log(q["length_m"] / 1e3)))
        ax[0].loglog(L, ref["no_breakage"]["runtime_per_km_s"] * L / 1e3, "k:", lw=0.8, label="proportional")
    ax[0].legend(fontsize=7)
    ax[0].set_xlabel("line length (m), repeated 13 m straight + bend units")
    ax[0].set_ylabel("Monte Carlo runtime, 10,000 particles (s)")
    ps = p["particle_scaling"]
    ax[1].loglog([r["particles"] for r in ps], [r["runtime_per_seed_s"] for r in ps], "o-")
    ax[1].set_xlabel("representative particles N")
    ax[1].set_ylabel("runtime per seed (s)")
    fig.suptitle(f"predictor cost scaling on {m['cpu']}", fontsize=10)
    fig.savefig(docs / "predictor_scaling.png", dpi=110)
    plt.close(fig)


# The shipped inputs each part measures with (hashed into its provenance: workflows.targets marks a
# target stale when they change); the predictor part runs on the synthetic demo file.
PART_INPUTS = {part: ("machine_functions", "sweep_config") for part in (
    "predictor_vs_cfd_dem", "straight_development", "closure", "interpolation", "generalization", "bend_model")}
PART_INPUTS.update(cfd_dem=("sweep_config",), cfd_dem_resolution=("sweep_config",))


def _run_part(name: str, fn, results: dict, out: Path) -> None:
    from predictor.provenance import provenance, write_json_atomic

    print(f"bench: {name} ...", flush=True)
    t = time.perf_counter()
    try:
        r = fn()
    except Exception as exc:  # a stage that cannot run here is recorded, not hidden
        r = {"skipped": f"{exc.__class__.__name__}: {exc}", "traceback": traceback.format_exc(limit=3)}
    r["bench_wall_s"] = time.perf_counter() - t
    from workflows.targets import part_targets

    tg = part_targets(name, r)   # goal, value and met of each target, from this run's numbers
    if tg is not None:
        r["targets"] = tg
    from workflows.targets import TRACKED_INPUTS

    inputs = {k: REPO / TRACKED_INPUTS[k] for k in PART_INPUTS.get(name, ())}
    doc = {"format_version": 1, "machine": results["machine"], **r, "provenance": provenance(f"bench.{name}", inputs)}
    previous = _previous_result(out / f"{name}.json")
    failed = out / f"{name}.failed.json"
    if "skipped" in r and previous is not None:
        # a part that failed here (a solver missing, a child stopped by a signal) never replaces a
        # measured result: that stays, the failure goes beside it (without targets: the table
        # judges the measured result)
        write_json_atomic(failed, {k: v for k, v in doc.items() if k != "targets"})
        print(f"bench: {name} failed ({r['skipped']}); {out / f'{name}.json'} kept, the failure in "
              f"{out / f'{name}.failed.json'}", file=sys.stderr, flush=True)
        results[name] = previous
        return
    results[name] = r
    write_json_atomic(out / f"{name}.json", doc)   # every part has its own file
    if failed.exists():
        failed.unlink()                            # an earlier failure, superseded


def _previous_result(path: Path) -> dict | None:
    """The measured result stored at ``path`` (None: no file, unreadable, or itself a failure)."""
    try:
        prev = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return None if not isinstance(prev, dict) or "skipped" in prev else prev


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(REPO / "bench/results"))
    ap.add_argument("--docs", default=str(REPO / "docs"))
    ap.add_argument("--quick", action="store_true", help="smaller sweeps (a few minutes)")
    ap.add_argument("--reuse-cfd-dem", action="store_true",
                    help="generalization: keep the CFD-DEM statistics of bench/results/generalization.json and rerun "
                         "only the predictor (after a predictor or machine-function change; the CFD-DEM inputs unchanged)")
    ap.add_argument("--keep-runs", default=None, metavar="DIR",
                    help="generalization: keep each layout's CFD-DEM run in DIR/<layout> (a new folder; for "
                         "python -m bench.segments DIR)")
    ap.add_argument("--only", default=None, help="comma-separated parts: predictor,fitting,gas,cfd_dem,cfd_dem_resolution,predictor_vs_cfd_dem,straight_development,closure,interpolation,generalization,bend_model,charts")
    a = ap.parse_args(argv)
    out, docs = Path(a.out), Path(a.docs)
    out.mkdir(parents=True, exist_ok=True)
    docs.mkdir(parents=True, exist_ok=True)
    only = set(a.only.split(",")) if a.only else None
    results = {"machine": machine()}

    parts = {"predictor": lambda: bench_predictor(a.quick)}
    try:
        from bench.fitting import bench_fitting

        parts["fitting"] = lambda: bench_fitting(quick=a.quick)
    except ImportError as exc:
        results["fitting"] = {"skipped": str(exc)}
    try:
        from bench.gas import bench_gas

        parts["gas"] = lambda: bench_gas(quick=a.quick)
    except ImportError as exc:
        results["gas"] = {"skipped": str(exc)}
    try:
        from bench.cfd_dem import (bench_cfd_dem, bench_closure, bench_interpolation, bench_resolution,
                                   bench_straight_development, bench_unseen_layout)

        parts["cfd_dem"] = lambda: bench_cfd_dem(quick=a.quick)
        parts["cfd_dem_resolution"] = lambda: bench_resolution(quick=a.quick)
        parts["predictor_vs_cfd_dem"] = lambda: bench_unseen_layout(quick=a.quick)
        parts["straight_development"] = lambda: bench_straight_development(quick=a.quick)
        parts["closure"] = lambda: bench_closure(quick=a.quick)
        parts["interpolation"] = lambda: bench_interpolation(quick=a.quick)
        from bench.generalization import bench_generalization

        parts["generalization"] = lambda: bench_generalization(quick=a.quick, reuse_cfd_dem=a.reuse_cfd_dem,
                                                               keep_runs=a.keep_runs)
        from bench.bend_model import bench_bend_model

        parts["bend_model"] = lambda: bench_bend_model(quick=a.quick)   # after generalization: its reference
    except ImportError as exc:
        for k in ("cfd_dem", "cfd_dem_resolution", "predictor_vs_cfd_dem", "straight_development", "closure",
                  "interpolation", "generalization", "bend_model"):
            results[k] = {"skipped": str(exc)}
    for name, fn in parts.items():
        if only is None or name in only:
            _run_part(name, fn, results, out)
        elif (out / f"{name}.json").exists():  # keep the earlier measurement of a part not rerun
            results[name] = json.loads((out / f"{name}.json").read_text())
        elif (out / "speed_accuracy.json").exists():
            earlier = json.loads((out / "speed_accuracy.json").read_text()).get(name)
            if earlier:
                results[name] = earlier

    from predictor.provenance import provenance, write_json_atomic

    sa = {"format_version": 1, "machine": results["machine"],
          "predictor": {k: results.get("predictor", {}).get(k) for k in ("particle_scaling", "mc_error_slope")},
          "cfd_dem_resolution": results.get("cfd_dem_resolution"),
          "predictor_vs_cfd_dem": results.get("predictor_vs_cfd_dem"),
          "provenance": provenance("bench.speed_accuracy")}
    write_json_atomic(out / "speed_accuracy.json", sa)
    draw_charts(results, docs)
    from workflows import targets

    # parts not rerun keep their numbers; their targets are judged again from them (same run, said in the file)
    targets.rerender_json(out)
    if out.resolve() == (REPO / "bench/results").resolve():   # the README quotes the committed results only
        targets.update_readme(REPO / "README.md", out)
    print(f"bench: wrote {out}/*.json and {docs}/speed_accuracy.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
