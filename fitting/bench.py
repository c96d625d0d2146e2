"""Benchmark of ``fitting fit`` on a synthetic log of about 1e6 rows: wall time and peak memory.

``bench_fitting(quick)`` is the part run by ``make bench`` (workflows.bench writes
``bench/results/fitting.json``); ``run(out_dir)`` measures and writes that file itself;
``python -m fitting.bench [--rows N] [--out DIR]`` runs it alone. Peak memory is reported two
ways: the tracemalloc peak of Python/numpy allocations during the fit, and the process peak
resident set size (``resource.getrusage``, includes the interpreter and libraries).
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import pyarrow.parquet as pq

from fitting.machine_functions import FitOptions, fit_logs
from fitting.synthetic import SyntheticCase, write_case
from predictor.provenance import provenance, write_json_atomic

ROWS_PER_PARTICLE = 8.3    # events per particle of the default synthetic case at u = 20 m/s (measured)


def measure(rows: int = 1_000_000, n_boot: int = 200, seed: int = 1, traced: bool = True) -> dict:
    """Generate a synthetic log of about ``rows`` rows, fit it, return time and memory."""
    with tempfile.TemporaryDirectory(prefix="fitting_bench_") as tmp:
        per_class = int(rows / ROWS_PER_PARTICLE / 3) + 1
        case = SyntheticCase(name="bench", u_gas_mps=20.0, particles_per_class=per_class)
        t = time.perf_counter()
        log = write_case(Path(tmp) / "bench", case, seed=seed)
        t_gen = time.perf_counter() - t
        n_rows = pq.read_metadata(log).num_rows
        opts = FitOptions(n_boot=n_boot, seed=seed, deterministic=True)
        if traced:
            tracemalloc.start()
        t = time.perf_counter()
        doc = fit_logs([log], options=opts, warn=lambda m: None)
        t_fit = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1] if traced else None
        if traced:
            tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB
    result = {
        "format_version": 1,
        "benchmark": "fitting fit, one synthetic log",
        "rows": int(n_rows), "groups": len(doc["groups"]), "bootstrap": n_boot,
        "generate_s": round(t_gen, 3), "fit_s": round(t_fit, 3),
        "rows_per_s": round(n_rows / t_fit, 1),
        "tracemalloc_peak_MB": round(peak / 2 ** 20, 1) if peak is not None else None,
        "max_rss_MB": round(rss / 2 ** 20, 1),
        "note": "tracemalloc adds some overhead to fit_s; max_rss covers the whole process",
    }
    return result


def bench_fitting(quick: bool = False) -> dict:
    """Entry point of ``make bench`` (workflows.bench writes bench/results/fitting.json)."""
    return measure(rows=200_000 if quick else 1_000_000)


def run(out_dir: str | Path = "bench/results", rows: int = 1_000_000, n_boot: int = 200, seed: int = 1) -> dict:
    """Measure and write ``out_dir/fitting.json``."""
    result = measure(rows, n_boot, seed)
    write_json_atomic(Path(out_dir) / "fitting.json",
                      {"format_version": 1, **result, "provenance": provenance("fitting.bench", seed=seed)})
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fitting.bench", description=__doc__)
    p.add_argument("--rows", type=int, default=1_000_000)
    p.add_argument("--bootstrap", type=int, default=200)
    p.add_argument("--out", type=Path, default=Path("bench/results"))
    a = p.parse_args(argv)
    r = run(a.out, rows=a.rows, n_boot=a.bootstrap)
    print(f"fitting bench: {r['rows']} rows, {r['groups']} groups, fit {r['fit_s']} s, "
          f"tracemalloc peak {r['tracemalloc_peak_MB']} MB, max RSS {r['max_rss_MB']} MB -> {a.out}/fitting.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
