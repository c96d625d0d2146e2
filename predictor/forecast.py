"""One forecast, end to end: regime checks, 1D flow, ODBA over several seeds, outputs.

This is the edge where files and processes meet the pure physics of flow1d, odba and
comminution; the CLI (``predictor run``) is a thin wrapper around :func:`forecast`.
"""
from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .layout import Bend, Layout, layout_to_dict
from .machine_functions import MachineFunctions
from .material import Material
from .validation import InputError

SUMMARY_FORMAT_VERSION = 1


class OutOfRangeWarning(UserWarning):
    """A layout asks for conditions outside the range the machine functions were fitted over."""


class NearPickupWarning(UserWarning):
    """The gas velocity passes the pick-up check but with less than the usual 20 % design margin."""


class NoisyForecastWarning(UserWarning):
    """The Monte Carlo confidence band is wider than the signal: more particles are needed."""


@dataclass
class Forecast:
    summary: dict
    stations_columns: dict   # the columns of stations.parquet, {name: (S,) float64 array}, in their order
    flow: "object"
    runs: list
    layout: "Layout | None" = None   # for the pictures (report.png segment names, report_3d.png)

    @property
    def stations(self):
        """The stations table (stations.parquet) as a pandas DataFrame, built once from
        ``stations_columns`` on first use (the forecast itself assembles the stations in numpy)."""
        df = self.__dict__.get("_stations_frame")
        if df is None:
            import pandas as pd

            df = self.__dict__["_stations_frame"] = pd.DataFrame(self.stations_columns)
        return df


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask; os.cpu_count where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def map_threads(fn, items: list, threads: int | None = None) -> list:
    """[fn(x) for x in items], side by side in ``threads`` threads (default: one per usable core).
    For independent Monte Carlo runs: the compiled ODBA engine releases the GIL, and every run has
    its own random stream, so the results do not depend on the thread count."""
    if threads is not None and threads < 1:
        raise ValueError("threads must be >= 1")
    n = min(len(items), threads or usable_cores())
    if n <= 1:
        return [fn(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    from .interrupts import STOP, Interrupted

    pool = ThreadPoolExecutor(n)
    try:
        return list(pool.map(fn, items))
    except (KeyboardInterrupt, Interrupted):    # a signal: the other runs stop at their next chunk
        STOP.set()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def post_bend_impacts_of(mf: MachineFunctions):
    """``flow1d.solve_flow``'s ``post_bend_impacts`` from the machine functions: N_inf and lambda of
    their post-bend law and the sliding loss mu (1 + e) v_n of one excess impact, with the mean
    normal velocity of the excess impacts' law (format 6; else the straight wall law's) and e, mu
    the DEM contact law the file's CFD-DEM used (its envelope). None without a post-bend law or
    contact law."""
    if getattr(mf, "post_bend_laws", None) is None or not mf.has("straight", "wall"):
        return None
    m = (mf.envelope or {}).get("material") or {}
    if not {"dem.restitution_pw", "dem.friction_pw"} <= set(m):
        return None
    e, mu = float(m["dem.restitution_pw"]), float(m["dem.friction_pw"])
    law = mf.post_bend_velocity_law or mf.laws[("straight", "wall")].impact_velocity

    def impacts(d_m, u_gas_mps, deflection_deg):
        n_inf, lam = mf.post_bend(d_m, u_gas_mps, deflection_deg)
        return n_inf, lam, mu * (1.0 + e) * law.mean(u_gas_mps, d_m, deflection_deg)
    return impacts


def solve_line_flow(layout: Layout, material: Material, mf: MachineFunctions, solids_friction_factor=None):
    """The steady 1D flow of the layout, with the bend velocity ratio of the machine functions and
    the axial loss of their post-bend excess impacts (:func:`post_bend_impacts_of`)."""
    from . import flow1d

    vr = mf.velocity_ratio if mf.velocity_ratio_law is not None else None
    sff = material.solids_friction_factor if solids_friction_factor is None else solids_friction_factor
    return flow1d.solve_flow(layout, material, bend_velocity_ratio=vr, solids_friction_factor=sff,
                             post_bend_impacts=post_bend_impacts_of(mf))


def line_regime(layout: Layout, material: Material, mf: MachineFunctions, solids_friction_factor=None):
    """Regime checks on the solved 1D flow, and that flow: ``(checks, flow, flow_error)``.

    The checks need the line's real pressure (hence gas density and velocity) profile: with the
    outlet pressure given, a gas-only estimate puts the inlet pressure too low and the inlet gas
    velocity too high (2x on a 1 km line). If the 1D flow cannot be solved as dilute phase, the
    checks fall back to the gas-only profile (usually they then name the cause: pick-up,
    saltation, choking) and ``flow`` is None, ``flow_error`` the solver's FlowError."""
    from . import regime
    from .flow1d import FlowError

    try:
        flow = solve_line_flow(layout, material, mf, solids_friction_factor)
    except FlowError as e:
        return regime.check_regime(layout, material), None, e
    return regime.check_regime(layout, material, flow), flow, None


def new_range_messages(before: list[str], along: list[str]) -> list[str]:
    """Messages of ``along`` (with the 1D flow's gas velocity range) on quantities that ``before``
    (inlet conditions) had no message for: the gas that expands out of the fitted range."""
    seen = {m.split()[0] for m in before}
    return [m for m in along if m.split()[0] not in seen]


def machine_function_range_messages(layout: Layout, mf: MachineFunctions, flow=None) -> list[str]:
    """Conditions of this layout outside the fitted range of the machine functions."""
    u = [layout.inlet_gas_velocity_mps()]
    if flow is not None:
        u = [float(np.min(flow.u_g_mps)), float(np.max(flow.u_g_mps))]
    defl = [s.deflection_deg for s in layout.segments if isinstance(s, Bend)]
    e = layout.solids.psd.edges_m
    return mf.out_of_range(u_gas_mps=u, d_m=[e[0], e[-1]], deflection_deg=defl or None)


class EnvelopeWarning(UserWarning):
    """The line leaves the validity envelope of its machine functions (predictor.envelope)."""


def envelope_violations(layout: Layout, material: Material, mf: MachineFunctions, flow, *, strict: bool = False,
                        quiet: bool = False) -> list:
    """The envelope check on the solved flow: ``--strict`` refuses (InputError naming the layout
    field of the first violation, all listed), otherwise one EnvelopeWarning each."""
    from .envelope import check_envelope

    found = check_envelope(mf.envelope, layout, material, flow)
    if found and strict:
        v = found[0]
        raise InputError(layout.source, v.field, v.value, "--strict refuses lines outside the machine functions' "
                         "validity envelope: " + "; ".join(x.message for x in found))
    for v in found if not quiet else ():
        warnings.warn(v.message, EnvelopeWarning, stacklevel=3)
    return found


def _extrapolation_notes(layout: Layout, mf: MachineFunctions, bend_model: str = "fitted") -> list[str]:
    segs = layout.segments
    after = [s.length_m for prev, s in zip(segs[:-1], segs[1:]) if isinstance(prev, Bend) and not isinstance(s, Bend)]
    other = [s.length_m for i, s in enumerate(segs) if not isinstance(s, Bend) and not (i and isinstance(segs[i - 1], Bend))]
    notes = mf.extrapolation_notes(after, other) if hasattr(mf, "extrapolation_notes") else []
    bends = [s.deflection_deg for s in segs if isinstance(s, Bend)]
    return notes + (mf.deflection_notes(bends, bend_model=bend_model) if hasattr(mf, "deflection_notes") else [])


def _t95(n: int) -> float:
    if n < 2:
        return float("nan")
    from scipy import special   # stdtrit is what stats.t.ppf evaluates (same bits), without importing scipy.stats

    return float(special.stdtrit(n - 1, 0.975))


def seed_band(values) -> dict:
    """Mean over seeds and the half-width of its 95 % interval, t_0.975,n-1 s / sqrt(n) (Student t; 2.78 for 5 seeds)."""
    v = np.asarray(values, dtype=float)
    half = _t95(len(v)) * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    return {"mean": float(v.mean()), "ci95": float(half), "per_seed": [float(x) for x in v]}


def check_inputs_together(layout: Layout, material: Material, mf: MachineFunctions) -> None:
    """Checks that need two input files at once (each valid on its own): a smallest fragment no smaller
    than the feed makes every particle unbreakable. (Feed sizes outside the machine functions' size
    classes are an extrapolation of their power laws in d: warned, refused with --strict.)"""
    d_lo = float(layout.solids.psd.edges_m[0])
    d_min = material.comminution.breakage.min_fragment_d_m
    if d_lo > 0.0 and d_min >= d_lo:
        raise InputError(material.source, "comminution.breakage.min_fragment_d_m", d_min,
                         f"must be below the smallest feed size of {layout.source} ({d_lo:g} m): particles below it "
                         "are never broken, so the forecast would show no breakage")
    from .machine_functions import check_covers_layout

    check_covers_layout(mf, layout)   # a segment kind without a law would be impact-free


def _diameter_scaling(mf: MachineFunctions, layout: Layout) -> dict | None:
    """The straight wall-rate factor the forecast applied for its pipe diameter (predictor.diameter_scaling)."""
    from .diameter_scaling import at_diameter, fitted_diameter_m

    D_fit = fitted_diameter_m(mf)
    if D_fit is None:
        return None
    return {"fitted_diameter_m": D_fit, "diameter_m": float(layout.pipe.diameter_m),
            "wall_rate_factor": at_diameter(mf, float(layout.pipe.diameter_m))[1]}


def forecast(layout: Layout, material: Material, mf: MachineFunctions, *, n_particles: int = 10000,
             seeds: list[int] | None = None, breakage: bool = True, strict: bool = False,
             override_regime: bool = False, progress: bool = False, solids_friction_factor: float | None = None,
             station_spacing_m: float | None = None, engine: str = "auto", threads: int | None = None,
             quiet: bool = False, max_events: float | None = None, bend_model: str = "auto") -> Forecast:
    """Run the predictor on one layout; returns the summary dict, the stations table and the flow.

    ``threads``: seeds run side by side in this many threads (default: one per usable core, at
    most one per seed; with fewer seeds than threads each seed's particles run in blocks side by
    side). Every particle has its own random stream and the compiled engine releases the GIL, so
    the result does not depend on the thread count. ``quiet``: no OutOfRangeWarning or
    NoisyForecastWarning (the summary records both anyway); for callers that run forecasts in
    threads, where ``warnings.catch_warnings`` is not safe. ``max_events``: refuse (InputError) a
    forecast whose expected collision events over all seeds (``odba.estimate_collision_events``,
    before the Monte Carlo) exceed it; default ``odba.DEFAULT_MAX_EVENTS``. ``bend_model``: "fitted"
    (the file's bend wall laws), "geometric" (each bend's from its geometry: predictor.bend_laws) or
    "auto" (geometric when the file records its DEM contact law: bend_laws.resolve_bend_model)."""
    from . import odba, regime

    t0 = time.perf_counter()
    if solids_friction_factor is None:
        solids_friction_factor = material.solids_friction_factor
    seeds = list(seeds if seeds is not None else [0, 1, 2, 3, 4])
    check_inputs_together(layout, material, mf)
    t_flow = time.perf_counter()
    checks, flow, flow_error = line_regime(layout, material, mf, solids_friction_factor)
    t_flow = time.perf_counter() - t_flow
    regime.enforce(checks, override=override_regime)
    if flow_error is not None:
        raise flow_error
    u_over_pickup, near_pickup = regime.pickup_design_margin(checks)
    if near_pickup and not quiet:
        warnings.warn(near_pickup, NearPickupWarning, stacklevel=2)
    msgs = _fitted_range_messages(layout, mf, flow, strict=strict, quiet=quiet)
    envelope = envelope_violations(layout, material, mf, flow, strict=strict, quiet=quiet)
    msgs = msgs + [v.message for v in envelope]

    bend_model = _checked_at_conditions(layout, mf, flow, station_spacing_m, bend_model)
    estimate = odba.estimate_collision_events(layout, flow, mf, n_particles, len(seeds), bend_model=bend_model)
    _refuse_too_many_events(estimate, odba.DEFAULT_MAX_EVENTS if max_events is None else float(max_events),
                            layout, mf, n_particles, len(seeds))
    t_mc = time.perf_counter()
    runs, n_threads = _run_seeds(layout, flow, mf, material, seeds, n_particles=n_particles, breakage=breakage,
                                 progress=progress, engine=engine, bend_model=bend_model,
                                 station_spacing_m=station_spacing_m, threads=threads)
    t_mc = time.perf_counter() - t_mc

    events = int(sum(int(np.sum(r.collisions_total)) for r in runs))
    result = _seed_results(flow, runs, _t95(len(seeds)))
    stations = _stations_columns(layout, flow, runs)
    from .segments import segment_results

    result["segments"], result["outlet_target"] = segment_results(layout, runs)
    result["resolved"] = _resolved(result["breakage_rate"], n_particles, len(seeds), quiet)
    runtime = time.perf_counter() - t0
    summary = {
        "format_version": SUMMARY_FORMAT_VERSION,
        "kind": "predictor_summary",
        "layout": layout_to_dict(layout),
        "material": material.name,
        "material_origin": material.comminution.origin_summary(),  # per function: a report's banner for borrowed ones
        "machine_functions": {"file": Path(mf.source).name, "synthetic": mf.synthetic,
                              "out_of_range": msgs, "extrapolated": _extrapolation_notes(layout, mf, bend_model),
                              "envelope_violations": [v.as_dict() for v in envelope],
                              "entry_length_m": mf.entry_length_m() if hasattr(mf, "entry_length_m") else None},
        "regime": [{"name": c.name, "ok": bool(c.ok), "value": float(c.value), "limit": float(c.limit), "message": c.message} for c in checks],
        "pickup_margin": {"u_over_pickup": u_over_pickup, "design_margin": regime.PICKUP_DESIGN_MARGIN,
                          "message": near_pickup},
        "settings": {"n_particles": n_particles, "seeds": seeds, "breakage": breakage, "engine": engine,
                     "bend_model": bend_model, "diameter_scaling": _diameter_scaling(mf, layout),
                     "comminution_model": material.comminution.model,
                     "solids_friction_factor": solids_friction_factor},
        "result": result,
        "cost": {"runtime_s": runtime, "flow_s": t_flow, "monte_carlo_s": t_mc, "collision_events": events,
                 "collision_events_estimate": estimate["events"],
                 "events_per_s": events / t_mc if t_mc > 0 else None, "threads": n_threads},
    }
    return Forecast(summary, stations, flow, runs, layout)


def _fitted_range_messages(layout: Layout, mf: MachineFunctions, flow, *, strict: bool, quiet: bool) -> list[str]:
    """The conditions outside the machine functions' fitted range, at the inlet and then along the line
    (the gas expands: its velocity range from the 1D flow, not only the inlet's, must be covered);
    ``strict`` refuses them (InputError), otherwise one OutOfRangeWarning each. Returns the messages
    along the line."""
    msgs = machine_function_range_messages(layout, mf)
    if msgs and strict:
        raise InputError(mf.source, "fitted_range", "; ".join(msgs),
                         "--strict refuses conditions outside the fitted range of the machine functions")
    for m in msgs if not quiet else ():
        warnings.warn(m, OutOfRangeWarning, stacklevel=3)

    # the gas expands along the line: its velocity range, not only the inlet's, must be covered
    msgs_flow = machine_function_range_messages(layout, mf, flow)
    along = new_range_messages(msgs, msgs_flow)
    if along and strict:
        raise InputError(mf.source, "fitted_range", "; ".join(along),
                         "--strict refuses conditions outside the fitted range of the machine functions "
                         "(the gas velocity along the line, from the 1D flow)")
    for m in along if not quiet else ():
        warnings.warn(m + " (gas velocity along the line, from the 1D flow)", OutOfRangeWarning, stacklevel=3)
    return msgs_flow


def _checked_at_conditions(layout: Layout, mf: MachineFunctions, flow, station_spacing_m: float | None,
                           bend_model: str) -> str:
    """The station spacing and the laws' physical bounds where this line extrapolates them (refused
    with InputError); returns the bend model resolved (bend_laws.resolve_bend_model)."""
    from .layout import check_station_spacing
    from .machine_functions import check_at_conditions

    check_station_spacing(layout, station_spacing_m)
    check_at_conditions(mf, layout, flow.u_g_mps)   # the laws' physical bounds where this line extrapolates them
    from .bend_laws import resolve_bend_model

    return resolve_bend_model(mf, bend_model)


def _refuse_too_many_events(estimate: dict, limit: float, layout: Layout, mf: MachineFunctions, n_particles: int,
                            n_seeds: int) -> None:
    """InputError (--max-events) when the expected collision events of the forecast exceed ``limit``."""
    if not estimate["events"] <= limit:
        pp_ = estimate["per_particle"]
        raise InputError("<command line>", "--max-events", limit,
                         f"the expected collision events of this forecast, {estimate['events']:.3g} ({pp_['wall']:.3g} "
                         f"wall + {pp_['particle']:.3g} particle-particle per feed particle, from the laws of "
                         f"{mf.source} along {layout.source}, x {n_particles} particles x {n_seeds} seeds), exceed "
                         "this limit: check the machine functions' rates, lower --particles or --seeds, or raise "
                         "--max-events (collision events)")


def _run_seeds(layout: Layout, flow, mf: MachineFunctions, material: Material, seeds: list[int], *, n_particles: int,
               breakage: bool, progress: bool, engine: str, bend_model: str, station_spacing_m: float | None,
               threads: int | None) -> tuple[list, int]:
    """The Monte Carlo (odba.run_odba) of every seed, side by side in threads (map_threads; the progress
    bar on the first seed), with extra stations every ``station_spacing_m``. Returns (runs, threads used)."""
    from . import odba

    kw = {}
    if station_spacing_m is not None:
        cl = layout.centreline()
        kw["stations_m"] = np.union1d(np.arange(0.0, cl.length_m, station_spacing_m), cl.s_edges_m)

    total = threads or usable_cores()
    n_threads = min(len(seeds), total)
    per_seed = max(1, total // n_threads)   # fewer seeds than threads: particle blocks side by side

    def one(i_seed):
        i, seed = i_seed
        return odba.run_odba(layout, flow, mf, material, n_particles=n_particles, seed=seed,
                             breakage=breakage, progress=progress and i == 0, engine=engine,
                             bend_model=bend_model, threads=per_seed, **kw)

    return map_threads(one, list(enumerate(seeds)), n_threads), n_threads * per_seed


def _seed_results(flow, runs: list, t95: float) -> dict:
    """The summary's result over the seeds: breakage rates with their 95 % bands (seed_band), the outlet
    size distribution (mean and t95 s / sqrt(n) per class), the flow's pressures and loading, the
    collisions per feed particle."""
    edges = runs[0].psd_edges_m
    out_psd = np.array([r.outlet_mass_fractions for r in runs])
    return {
        "breakage_rate": seed_band([r.breakage_rate for r in runs]),
        # the two definitions (docs/formats.md): the rig's (feed mass that left the feed size range)
        # and the lineages' (feed mass that ever broke, = breakage_rate)
        "breakage_rate_sieve": seed_band([r.breakage_rate_sieve for r in runs]),
        "breakage_rate_lineage": seed_band([r.breakage_rate_lineage for r in runs]),
        "sieve_loss": seed_band([r.sieve_loss for r in runs]),
        "pressure_drop_Pa": float(flow.pressure_drop_Pa),
        "outlet_psd": {"edges_m": [float(x) for x in edges],
                       "mass_fractions_mean": [float(x) for x in out_psd.mean(axis=0)],
                       "mass_fractions_ci95": [float(x) for x in (t95 * out_psd.std(axis=0, ddof=1) / np.sqrt(len(runs))
                                                                  if len(runs) > 1 else np.full(out_psd.shape[1], np.nan))]},
        "solids_loading_ratio": float(flow.solids_loading_ratio),
        "inlet_pressure_Pa": float(flow.P_Pa[0]),
        "outlet_pressure_Pa": float(flow.P_Pa[-1]),
        "collisions_per_particle": {k: float(np.mean([r.collisions_per_feed_particle[k] for r in runs]))
                                    for k in runs[0].collisions_per_feed_particle},
    }


def _resolved(br: dict, n_particles: int, n_seeds: int, quiet: bool) -> bool | None:
    """Whether the breakage rate's 95 % band is below half its value (None for one seed: no band, nothing
    to judge); a NoisyForecastWarning when it is not."""
    # one seed gives no band: nothing to judge (resolved = None)
    resolved = None if n_seeds < 2 else bool(br["ci95"] < 0.5 * max(br["mean"], 1e-300))
    if resolved is False and not quiet:
        warnings.warn(f"the 95 % confidence band of the breakage rate (+/- {100 * br['ci95']:.3g} %) is not "
                      f"below half its value ({100 * br['mean']:.3g} %): the forecast is Monte Carlo noise; "
                      f"raise --particles (now {n_particles}) or --seeds (now {n_seeds})",
                      NoisyForecastWarning, stacklevel=3)
    return resolved


def _stations_columns(layout: Layout, flow, runs: list) -> dict:
    """The stations table in numpy, {column: (S,) float64}: the mean over the seeds of each run's
    station records, then the 3D position (after s_m) and the 1D flow interpolated to the stations."""
    from .segments import station_xyz

    per_run = [r.station_columns() for r in runs]
    names = list(per_run[0])
    mean = np.mean([np.column_stack([np.asarray(c[n], dtype=float) for n in names]) for c in per_run], axis=0)
    s = mean[:, 0]
    xyz = station_xyz(layout, s)
    cols = {"s_m": s, "x_m": xyz[:, 0], "y_m": xyz[:, 1], "z_m": xyz[:, 2]}   # the stations on the 3D centreline
    cols.update({n: mean[:, j] for j, n in enumerate(names) if j})
    for name, arr in (("P_Pa", flow.P_Pa), ("u_g_mps", flow.u_g_mps), ("alpha_s", flow.alpha_s)):
        cols[name] = np.interp(s, flow.s_m, arr)
    for i, d in enumerate(flow.d_class_m):
        cols[f"u_p_mps_{d * 1e3:.3g}mm"] = np.interp(s, flow.s_m, flow.u_p_mps[i])
    return cols


def write_forecast(fc: Forecast, out: Path, inputs: dict[str, Path], on_numbers=None, workers=None) -> None:
    """Write summary.json, stations.parquet, report.png, report_3d.png, line.vtm (+ line/) and
    report.html atomically into ``out``, the numbers first: ``on_numbers(fc)`` (the CLI prints the
    breakage rate) is called once summary.json and stations.parquet are written, before the pictures,
    which take most of the writing time (issue #22). ``workers``: a started
    :class:`~predictor.picture_workers.PictureWorkers` draws the pictures in its processes (as
    ``predictor run`` does); without it they are drawn here, one after the other."""
    from .provenance import atomic_output_dir, provenance, write_json_atomic

    seeds = fc.summary["settings"]["seeds"]
    fc.summary["provenance"] = provenance("predictor", inputs=inputs, seed=seeds[0] if len(seeds) == 1 else seeds)
    with atomic_output_dir(out) as tmp:
        write_json_atomic(tmp / "summary.json", fc.summary)
        _write_stations(tmp / "stations.parquet", fc, inputs, seeds)
        if on_numbers is not None:
            on_numbers(fc)
        from .picture_workers import draw_pictures

        draw_pictures(tmp, fc, workers)   # report.png, report_3d.png, line.vtm, report.html


def _write_stations(path: Path, fc: Forecast, inputs: dict[str, Path], seeds) -> None:
    """stations.parquet: the stations table, straight from the numpy columns, with its units and provenance."""
    import pyarrow.parquet as pq

    from .provenance import provenance

    table = stations_table(fc.stations_columns)
    meta = {"format_version": 1, "units": {c: _unit(c) for c in fc.stations_columns},
            "provenance": provenance("predictor", inputs=inputs, seed=seeds, deterministic=True)}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                           b"attrition": json.dumps(meta, sort_keys=True).encode()})
    pq.write_table(table, path)


def stations_table(columns: dict):
    """The pyarrow table of the stations columns ({name: (S,) numeric array}), as
    ``pa.Table.from_pandas(pd.DataFrame(columns), preserve_index=False)`` makes it (same schema, same
    ``pandas`` metadata, NaN as null: the file is the same to the byte and pandas reads it back as
    before), without importing pandas (about 0.4 s of the command, issue #22). Other column types
    take the pandas path."""
    import pyarrow as pa

    arrays = {n: np.asarray(c) for n, c in columns.items()}
    if not all(a.ndim == 1 and a.dtype.kind in "fiu" and a.dtype.isnative for a in arrays.values()):
        import pandas as pd

        return pa.Table.from_pandas(pd.DataFrame(columns), preserve_index=False)
    from importlib.metadata import version

    table = pa.Table.from_arrays([_arrow_array(a) for a in arrays.values()], names=list(arrays))
    pandas_meta = {"index_columns": [], "column_indexes": [],
                   "columns": [{"name": n, "field_name": n, "pandas_type": str(a.dtype), "numpy_type": str(a.dtype),
                                "metadata": None} for n, a in arrays.items()],
                   "attributes": {}, "creator": {"library": "pyarrow", "version": pa.__version__},
                   "pandas_version": version("pandas")}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _arrow_array(a: np.ndarray):
    """A numeric numpy column as a pyarrow array, NaN as null, built from its buffers (``pa.array``
    on a numpy array imports pandas to look for its types)."""
    import pyarrow as pa

    a = np.ascontiguousarray(a)
    missing = np.isnan(a) if a.dtype.kind == "f" else np.zeros(len(a), dtype=bool)
    n_missing = int(missing.sum())
    valid = pa.py_buffer(np.packbits(~missing, bitorder="little")) if n_missing else None
    return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), len(a), [valid, pa.py_buffer(a)], null_count=n_missing)


def _unit(col: str) -> str:
    """The unit of a stations column, from its name (``u_p_mps_7.94mm``: a particle velocity of the 7.94 mm
    class, m/s; ``mass_frac_0-7mm``: a mass fraction, 1)."""
    if col.startswith("mass_frac_"):
        return "1"
    if col.startswith("u_p_mps_"):
        return "m/s"
    for suffix, unit in (("_m", "m"), ("_Pa", "Pa"), ("_mps", "m/s")):
        if col.endswith(suffix):
            return unit
    return "1"
