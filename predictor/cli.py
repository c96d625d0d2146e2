"""``predictor``: forecast particle attrition along a pneumatic conveying line.

Subcommands: run, check, calibrate, validate, compare, optimise. Units are SI everywhere (m, s, kg, Pa, m/s);
angles in degrees. Exit codes: 0 success, 2 bad input or a case outside the model's
validity (the message names the file, the field and the allowed range), 1 internal error.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .provenance import PROJECT_VERSION
from .validation import EXIT_INPUT_ERROR, InputError

EPILOG = """units: lengths and diameters in m, velocities in m/s, pressures in Pa (absolute),
mass flows in kg/s, temperatures in K, angles in degrees. File formats: docs/formats.md."""
RIG_EPILOG = """units: the schemes CSV keeps the rig paper's columns and units: alpha_deg (elbow angle
between the legs, deg; deflection = 180 - alpha), d_lo_mm / d_hi_mm (feed size class, mm), va_mps
(air velocity, m/s), pa_mpa (the rig's air pressure, MPa gauge, read as in the rig's README),
pbr_pct (breakage rate, %), dp_kpa (pressure drop, kPa). Outputs use the same units (pred_pbr_pct,
pred_dp_kpa, deviations in %). File formats: docs/formats.md."""


def _inputs(args):
    from .layout import load_layout
    from .machine_functions import load_machine_functions
    from .material import load_material

    layout = getattr(args, "parsed_layout", None) or load_layout(args.layout)   # parsed once (_input_paths)
    mat_path = Path(args.material) if args.material else layout.material_path
    if mat_path is None:
        raise InputError(str(args.layout), "material", None, "give --material or a 'material' key in the layout")
    mf_path = Path(args.machine_functions) if args.machine_functions else layout.machine_functions_path
    if mf_path is None:
        raise InputError(str(args.layout), "machine_functions", None,
                         "give --machine-functions or a 'machine_functions' key in the layout")
    for key, given, path in (("material", args.material, mat_path), ("machine_functions", args.machine_functions, mf_path)):
        if not given and not Path(path).exists():     # named by the layout: say so, and relative to what
            raise InputError(str(args.layout), key, str(path),
                             "file does not exist (a relative path is taken from the layout file's folder)")
    return layout, load_material(mat_path), load_machine_functions(mf_path), mat_path, mf_path


def cmd_run(args) -> int:
    """``predictor run``: the picture workers start first (predictor.picture_workers: they import
    matplotlib and pyvista while the forecast runs), unless PREDICTOR_PICTURE_WORKERS=0."""
    from .picture_workers import maybe_workers

    with maybe_workers() as workers:
        return _run(args, workers)


def _run(args, workers) -> int:
    from .forecast import (EnvelopeWarning, NearPickupWarning, NoisyForecastWarning, OutOfRangeWarning, forecast,
                           write_forecast)

    layout, material, mf, mat_path, mf_path = _inputs(args)
    seeds = list(range(args.seed, args.seed + args.seeds))
    ident = _strength_uncertainty_input(args, material)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OutOfRangeWarning)
        warnings.simplefilter("always", NoisyForecastWarning)
        warnings.simplefilter("always", NearPickupWarning)
        warnings.simplefilter("always", EnvelopeWarning)
        fc = forecast(layout, material, mf, n_particles=args.particles, seeds=seeds,
                      breakage=not args.no_breakage, strict=args.strict, override_regime=args.override_regime,
                      progress=not args.quiet, station_spacing_m=args.station_spacing, engine=args.engine,
                      threads=args.threads, max_events=args.max_events, bend_model=args.bend_model)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    inputs = {"layout": Path(args.layout), "material": mat_path, "machine_functions": mf_path}
    if ident is not None:
        fc.summary["result"]["strength_uncertainty"] = _strength_band(args, layout, mf, material, seeds, ident)
        inputs["strength_uncertainty"] = Path(args.strength_uncertainty)
    from . import report_html

    report_html.INTERACTIVE_3D = not args.no_interactive_3d
    def numbers(fc):   # printed once summary.json is written, before the pictures (issue #22)
        r = fc.summary["result"]
        print(f"breakage rate {100 * r['breakage_rate']['mean']:.3f} % +/- {100 * r['breakage_rate']['ci95']:.3f} % "
              f"(95 % CI, {len(seeds)} seeds x {args.particles} particles); pressure drop "
              f"{r['pressure_drop_Pa']:.0f} Pa; runtime {fc.summary['cost']['runtime_s']:.2f} s", flush=True)

    write_forecast(fc, Path(args.out), inputs, on_numbers=numbers, workers=workers)
    if mf.synthetic:
        print("note: machine functions are synthetic: this forecast is illustrative", file=sys.stderr)
    for note in fc.summary["machine_functions"].get("extrapolated") or []:   # softer than a range warning
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {args.out}/summary.json, stations.parquet, report.png, report_3d.png, line.vtm, report.html")
    return 0


def _strength_uncertainty_input(args, material):
    """The identifiability file of --strength-uncertainty, checked against the material (or None)."""
    if args.strength_uncertainty is None:
        return None
    from .strength_uncertainty import check_matches, load_identifiability

    if args.no_breakage:
        raise InputError("<command line>", "--strength-uncertainty", args.strength_uncertainty,
                         "needs breakage on (drop --no-breakage)")
    if not 2 <= args.strength_draws <= 200:
        raise InputError("<command line>", "--strength-draws", args.strength_draws, "must be in [2, 200]")
    ident = load_identifiability(args.strength_uncertainty)
    check_matches(ident, material)
    return ident


def _strength_band(args, layout, mf, material, seeds, ident) -> dict:
    """The breakage rate over strength draws (predictor/strength_uncertainty.py), same settings as the run."""
    from .forecast import forecast
    from .strength_uncertainty import breakage_band

    def run(mat):
        with warnings.catch_warnings():      # the run above has reported them
            warnings.simplefilter("ignore")
            return forecast(layout, mat, mf, n_particles=args.particles, seeds=seeds, breakage=True, strict=args.strict,
                            override_regime=args.override_regime, progress=False, station_spacing_m=args.station_spacing,
                            engine=args.engine, threads=args.threads, max_events=args.max_events,
                            bend_model=args.bend_model)

    band = breakage_band(material, ident, run, n_draws=args.strength_draws, seed=args.seed)
    for q in ("breakage_rate", "breakage_rate_sieve"):
        b = band.get(q)
        if b:
            print(f"strength uncertainty ({args.strength_draws} draws): {q.replace('_', ' ')} {100 * b['p2.5']:.3f} - "
                  f"{100 * b['p97.5']:.3f} % (2.5-97.5 %), median {100 * b['p50']:.3f} %", flush=True)
    return band


def cmd_check(args) -> int:
    from .forecast import line_regime, machine_function_range_messages, new_range_messages
    from . import regime

    from .forecast import check_inputs_together
    from .machine_functions import check_at_conditions

    layout, material, mf, _, _ = _inputs(args)
    check_inputs_together(layout, material, mf)     # as `run`: a segment kind without a law, unbreakable feed
    # the checks run on the solved 1D flow, as `run` does (its pressure sets the gas velocity)
    checks, flow, flow_error = line_regime(layout, material, mf)
    if flow is not None:
        check_at_conditions(mf, layout, flow.u_g_mps)   # the laws' physical bounds where this line extrapolates them
    for c in checks:
        print(("ok    " if c.ok else "FAIL  ") + c.message)
    if flow_error is not None:
        print(f"FAIL  1D flow: {flow_error} (checks above on a gas-only pressure profile)")
    msgs = machine_function_range_messages(layout, mf)
    near_pickup = regime.pickup_design_margin(checks)[1]
    if near_pickup:
        msgs = [near_pickup] + msgs
    if flow is not None and all(c.ok for c in checks):
        # the gas expands along the line: its velocity range from the 1D flow (as `run` checks it)
        along = new_range_messages(msgs, machine_function_range_messages(layout, mf, flow))
        msgs += [m + " (gas velocity along the line, from the 1D flow)" for m in along]
    envelope = []
    if flow is not None:
        from .envelope import check_envelope

        envelope = check_envelope(mf.envelope, layout, material, flow)
        msgs += [v.message for v in envelope]
    for m in msgs:
        print("warn  " + m)
    if args.strict and envelope:
        v = envelope[0]
        raise InputError(str(args.layout), v.field, v.value,
                         "--strict refuses lines outside the machine functions' validity envelope (the warn lines above)")
    if flow_error is not None or not all(c.ok for c in checks):
        failed = [c.name for c in checks if not c.ok]
        fields = "; ".join(f"{n}: {regime.CHECK_FIELDS.get(n, '?')}" for n in failed)
        print(f"error: {args.layout}: outside dilute-phase conveying (the FAIL lines above; fields that move "
              f"them: {fields or 'see the 1D flow message'})", file=sys.stderr)
        return EXIT_INPUT_ERROR
    return 0


def cmd_calibrate(args) -> int:
    from .calibrate import calibrate_cli

    return calibrate_cli(args)


def cmd_validate(args) -> int:
    from .calibrate import validate_cli

    return validate_cli(args)


def _replace_opt(sp) -> None:
    sp.add_argument("--replace", action="store_true",
                    help="replace --out if it is an earlier output of this toolchain (it holds the marker "
                         ".attrition-output.json and nothing else); without it an existing non-empty --out is "
                         "refused")


def _common(sp) -> None:
    sp.add_argument("layout", help="layout TOML (docs/formats.md section 1)")
    sp.add_argument("--material", help="material TOML (default: the layout's 'material')")
    sp.add_argument("--machine-functions", help="machine-function JSON (default: the layout's 'machine_functions')")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="predictor", description=__doc__.split("\n\n")[0], epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"predictor {PROJECT_VERSION}")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_run, _add_check, _add_calibrate, _add_validate):
        add(sub)
    from .design_cli import add_subcommands

    add_subcommands(sub, _common, _replace_opt)   # compare, optimise
    return p


def _add_run(sub) -> None:
    r = sub.add_parser("run", help="forecast the size distribution along the line", epilog=EPILOG,
                       description="Forecast breakage and the size distribution along the line (1D flow + ODBA).")
    _common(r)
    r.add_argument("--out", required=True, help="new output folder (summary.json, stations.parquet, report.png); never an input's folder")
    r.add_argument("--particles", type=int, default=10000, help="representative particles per seed (default 10000)")
    r.add_argument("--seed", type=int, default=0, help="first random seed (default 0)")
    r.add_argument("--seeds", type=int, default=5, help="independent seeds for the 95 %% confidence band (default 5)")
    r.add_argument("--station-spacing", type=float, default=None, help="extra stations every this many m")
    r.add_argument("--no-breakage", action="store_true", help="switch breakage off (collision statistics only)")
    r.add_argument("--strict", action="store_true", help="refuse conditions outside the machine functions' fitted range")
    r.add_argument("--override-regime", action="store_true",
                   help="run even when the regime checks say the flow is not dilute phase (results then unreliable)")
    r.add_argument("--engine", choices=("auto", "numpy", "numba"), default="auto",
                   help="Monte Carlo engine: numba (compiled, default when installed) or numpy; each is "
                        "deterministic, they agree statistically")
    r.add_argument("--bend-model", choices=("auto", "fitted", "geometric"), default="auto",
                   help="bend wall impacts: geometric (each bend's from its R/D, deflection, pipe diameter and 1D "
                        "entry speed in m/s, through a rebound chain with the fitting cases' DEM contact law; "
                        "docs/bend_model.md), fitted (the machine functions' bend laws, a power law in deflection "
                        "at the fitted R/D), or auto (default: geometric when the file records its DEM contact law)")
    r.add_argument("--threads", type=int, default=None,
                   help="threads of the Monte Carlo (default: one per core): seeds side by side, and with fewer "
                        "seeds than threads each seed's particles in blocks side by side; every particle has its "
                        "own random stream, so the result does not depend on it")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--no-interactive-3d", action="store_true",
                   help="leave the interactive 3D view (vtk.js, 1.2-1.8 MB and 0.1-0.4 s per run) out of report.html; "
                        "report_3d.png and line.vtm are written all the same")
    r.add_argument("--max-events", type=float, default=None,
                   help="refuse the forecast when its expected number of collision events (all particles and seeds, "
                        "estimated from the machine functions before the Monte Carlo; a count, no unit) exceeds this "
                        "(default 2e9, about 5 min of one core)")
    r.add_argument("--strength-uncertainty", default=None, metavar="IDENTIFIABILITY_JSON",
                   help="also run the forecast for strength parameter sets drawn from the calibration's intervals "
                        "(the JSON of python -m workflows.identifiability, e.g. bench/results/identifiability.json; "
                        "it must belong to the material's calibration) and report the breakage rate's 2.5-97.5 %% "
                        "range over them in summary.json (result.strength_uncertainty)")
    r.add_argument("--strength-draws", type=int, default=8,
                   help="parameter sets drawn for --strength-uncertainty (default 8; each costs one forecast)")
    _replace_opt(r)
    r.set_defaults(func=cmd_run)


def _add_check(sub) -> None:
    c = sub.add_parser("check", help="run only the regime checks (pick-up, saltation, loading, choking)", epilog=EPILOG,
                       description="Regime checks on the solved 1D flow (pick-up, saltation, solids loading, choking) "
                                   "and the machine functions' fitted range; exit 2 when a check fails.")
    _common(c)
    c.add_argument("--strict", action="store_true",
                   help="exit 2 when the line leaves the machine functions' validity envelope (pipe diameter, R/D, "
                        "bend planes, inclinations, gas density, Stokes number, loading, solids fraction, material)")
    c.set_defaults(func=cmd_check)


def _add_calibrate(sub) -> None:
    cal = sub.add_parser("calibrate", help="fit comminution parameters to measured breakage rates", epilog=RIG_EPILOG,
                         description="Fit the rig's pressure-drop values on the measured pressure drops, then the "
                                     "comminution parameters on the measured breakage rates (least squares on the "
                                     "relative deviations); optionally leave-one-out cross-validation.")
    cal.add_argument("rig", help="rig name that turns CSV rows into layouts (gangue_elbow)")
    cal.add_argument("schemes", help="CSV of schemes with measured breakage rates (and pressure drops)")
    cal.add_argument("--material", required=True, help="material TOML with starting values")
    cal.add_argument("--machine-functions", required=True, help="machine-function JSON")
    cal.add_argument("--params", default="strength_F50_N,strength_shape",
                     help="comma-separated parameters to fit on the breakage rates: comminution parameters "
                          "(strength_F50_N [N], strength_shape, strength_size_exponent, ...) and rig parameters "
                          "(outlet_impact_velocity_ratio); default strength_F50_N,strength_shape. The pressure-drop "
                          "values (--pressure-drop-params) are fitted first, on the measured pressure drops")
    cal.add_argument("--pressure-drop-params", default="feed_velocity_ratio,line_gauge_fraction_of_pa",
                     help="comma-separated values fitted on the measured pressure drops (flow model only) before the "
                          "breakage fit: feed_velocity_ratio (particle / gas velocity at the upstream transmitter), "
                          "line_gauge_fraction_of_pa (line gauge pressure / air pressure), solids_friction_factor "
                          "(multiplier of the published solids wall friction); one left out keeps its value from "
                          "the material or rig file (default: feed_velocity_ratio,line_gauge_fraction_of_pa; the "
                          "friction stays the published one, which gives the CFD-DEM particle speed)")
    cal.add_argument("--start", default="",
                     help="starting values of the breakage parameters, NAME=VALUE,... (default: the values in the "
                          "material and rig files). A fixed start makes a repeated calibration give the same result "
                          "(the Makefile passes one), where starting from the last calibrated file would not")
    cal.add_argument("--particles", type=int, default=2000, help="representative particles per scheme (default 2000)")
    cal.add_argument("--seed", type=int, default=0,
                     help="first of the common random-number seeds of every evaluation (default 0)")
    cal.add_argument("--loo", action="store_true", help="also run leave-one-out cross-validation")
    cal.add_argument("--out", required=True, help="output folder (calibration.json, material TOML, residuals.csv)")
    _replace_opt(cal)
    cal.set_defaults(func=cmd_calibrate)


def _add_validate(sub) -> None:
    v = sub.add_parser("validate", help="predict every scheme of a rig CSV and compare with measurements", epilog=RIG_EPILOG,
                       description="Predict the breakage rate and pressure drop of every row of a schemes CSV "
                                   "(measured columns may be empty) and, where measured, their deviations.")
    v.add_argument("rig", help="rig name (gangue_elbow)")
    v.add_argument("schemes", help="CSV with the columns of gangue_elbow_calibration.csv (measured columns may be empty)")
    v.add_argument("--material", default=None, help="material TOML (default: the rig's calibrated material)")
    v.add_argument("--machine-functions", default=None, help="machine-function JSON (default: the rig's file)")
    v.add_argument("--particles", type=int, default=4000,
                   help="representative particles per scheme and seed (default 4000; 2 seeds)")
    v.add_argument("--seed", type=int, default=0, help="first of the 2 seeds, seed and seed + 1 (default 0)")
    v.add_argument("--out", required=True,
                   help="output folder: predictions.csv with pred_pbr_pct (%%), pred_dp_kpa (kPa), the deviations (%%), "
                        "u_over_pickup (gas / pick-up velocity, lowest along the line) and regime (failed regime checks)")
    _replace_opt(v)
    v.set_defaults(func=cmd_validate)


# numeric options and their allowed ranges (checked once, before any work starts)
_ARG_RANGES = {"particles": (1, "an integer >= 1"), "seeds": (1, "an integer >= 1"), "seed": (0, "an integer >= 0"),
               "threads": (1, "an integer >= 1"), "station_spacing": (1e-6, "a length > 0 m"),
               "max_events": (1, "a number of collision events >= 1")}


def _input_paths(args) -> list[Path]:
    """Every file the command reads (an output may not be, hold or lie inside their folders)."""
    paths = [getattr(args, k, None) for k in ("layout", "material", "machine_functions", "schemes")]
    if getattr(args, "layout", None) and Path(args.layout).is_file():
        from .layout import load_layout

        layout = load_layout(args.layout)           # a bad layout is reported here as it would be later
        args.parsed_layout = layout                 # the command reuses it: one parse, one centreline
        paths += [layout.material_path, layout.machine_functions_path]
    if getattr(args, "rig", None):
        from .calibrate import RIG_DEFAULTS
        from .rigs import rig_toml

        root = Path(__file__).resolve().parents[1]
        paths += [rig_toml(args.rig)] + [root / p for p in RIG_DEFAULTS.get(args.rig, ())]
    return [Path(p) for p in paths if p]


def _check_args(args) -> None:
    for name, (lo, allowed) in _ARG_RANGES.items():
        v = getattr(args, name, None)
        if v is not None and not v >= lo:
            raise InputError("<command line>", "--" + name.replace("_", "-"), v, f"must be {allowed}")


def _dispatch(args) -> int:
    """Check the arguments, claim --out (checked against the inputs, locked) and run the command."""
    from .outputs import claim_output

    _check_args(args)
    if getattr(args, "out", None) is None:
        return args.func(args)
    with claim_output(args.out, _input_paths(args), replace=args.replace):
        return args.func(args)


def main(argv: list[str] | None = None) -> int:
    from .interrupts import Interrupted, install_handlers

    args = build_parser().parse_args(argv)
    install_handlers()
    try:
        return _dispatch(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INPUT_ERROR
    except Interrupted as exc:
        print(f"predictor: {exc}; nothing was written", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # regime errors carry their own clear message
        from . import regime

        if isinstance(exc, regime.RegimeError):
            where = f"{args.layout}: " if getattr(args, "layout", None) else ""
            print(f"error: {where}{exc}", file=sys.stderr)
            return EXIT_INPUT_ERROR
        raise


if __name__ == "__main__":
    sys.exit(main())
