"""Compile the numba Monte Carlo kernel once into numba's on-disk cache (``cache=True``: the
``__pycache__`` beside predictor/odba.py), so that the first ``predictor run`` after an install does
not pay the compilation (about 8 s on the 2-core machine; a cached load is about 0.3 s).

``make setup`` runs it (``python -m predictor._warm``) after installing the package and again
whenever the engine's files change. numba invalidates a cached function when its own source file
changes, not when a function it calls from another file does (the kernel in odba_kernel.py calls
the streams of rng_streams.py), so the warm-up first deletes the engine's cached files.
It runs a tiny forecast of each shipped example (a few particles, one seed, no files written),
so the kernel is compiled for the argument types the examples' machine functions give it.
"""
from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

EXAMPLES = ("demo_elbow.toml", "gangue_plant_line.toml", "long_line_1km.toml")


ENGINE_MODULES = ("odba", "odba_kernel", "rng_streams")


def clear_engine_cache() -> int:
    """Delete numba's cached files (``__pycache__/<module>.*.nbi|nbc``) of the engine's modules; returns
    how many. Must run before anything imports the engine in this process."""
    cache = Path(__file__).resolve().parent / "__pycache__"
    gone = 0
    for mod in ENGINE_MODULES:
        for p in list(cache.glob(f"{mod}.*.nbi")) + list(cache.glob(f"{mod}.*.nbc")):
            p.unlink(missing_ok=True)
            gone += 1
    return gone


def warm(examples_dir: Path | None = None, n_particles: int = 20) -> dict:
    """Run each example's Monte Carlo on ``n_particles`` particles with the numba engine; returns
    {example: seconds}. Without numba there is nothing to compile (an empty dict)."""
    from . import odba

    if not odba.HAVE_NUMBA:
        return {}
    from .forecast import solve_line_flow
    from .layout import load_layout
    from .machine_functions import load_machine_functions
    from .material import load_material

    root = examples_dir or Path(__file__).resolve().parents[1] / "examples"
    took = {}
    for name in EXAMPLES:
        path = root / name
        if not path.is_file():
            continue
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lay = load_layout(path)
            mat, mf = load_material(lay.material_path), load_machine_functions(lay.machine_functions_path)
            flow = solve_line_flow(lay, mat, mf)
            odba.run_odba(lay, flow, mf, mat, n_particles=n_particles, seed=0, engine="numba")
        took[name] = time.perf_counter() - t0
    return took


def main() -> int:
    t0 = time.perf_counter()
    clear_engine_cache()
    try:
        took = warm()
    except Exception as exc:  # noqa: BLE001 - a failed warm-up only means the first run compiles
        print(f"numba warm-up skipped ({type(exc).__name__}: {exc}); the first predictor run compiles the kernel",
              file=sys.stderr)
        return 0
    if took:
        print(f"numba kernel compiled and cached ({', '.join(took)}; {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
