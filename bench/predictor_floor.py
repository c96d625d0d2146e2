"""The cost floor of a collision event on this machine: the random variates and transcendental
functions one ODBA event needs, and nothing else (issue #22's "RNG limit").

Per event the compiled engine needs at least: a standard normal (the lognormal impact velocity,
ln v = ln median + sigma Z), one exp (v itself), one exp (the contact force in log space,
F = exp(ln K + 1.2 ln v)) and one exponential waiting time (-ln U, one log). This loop draws
those from the engine's own generator (predictor.rng_streams: xoshiro256**, ziggurat), keeps
the values live (a running sum and the strength comparison) and does no bookkeeping: no tables,
no clocks, no state. ``floor_ns_per_event`` is its time per event; the engine cannot be faster
than that with the same generator and the same laws, so its distance to the floor measures the
bookkeeping.
"""
from __future__ import annotations

import math
import time

import numba
import numpy as np

from predictor.rng_streams import new_streams, next_exponential, next_normal


@numba.njit(cache=True, nogil=True)
def _floor_loop(state, n_events, ln_median, sigma, ln_K, strength_N, rate_per_s):
    s0, s1, s2, s3 = state[0, 0], state[0, 1], state[0, 2], state[0, 3]
    t = 0.0
    v_sum = 0.0
    broke = 0
    for _ in range(n_events):
        z, s0, s1, s2, s3 = next_normal(s0, s1, s2, s3)
        lv = ln_median + sigma * z
        v_sum += math.exp(lv)
        if math.exp(ln_K + 1.2 * lv) >= strength_N:
            broke += 1
        e, s0, s1, s2, s3 = next_exponential(s0, s1, s2, s3)
        t += e / rate_per_s
    state[0, 0], state[0, 1], state[0, 2], state[0, 3] = s0, s1, s2, s3
    return t, v_sum, broke


def floor_ns_per_event(n_events: int = 20_000_000, reps: int = 3) -> dict:
    """Median time per event of the floor loop over ``reps`` runs (after a compile/warm-up call)."""
    state = new_streams(0, 1)
    args = (math.log(8.0), 0.35, math.log(300.0), 2.0e4, 40.0)
    _floor_loop(state, 1000, *args)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        _floor_loop(state, n_events, *args)
        times.append(time.perf_counter() - t0)
    ns = 1e9 * float(np.median(times)) / n_events
    return {"floor_ns_per_event": ns, "floor_events_per_s": 1e9 / ns, "events": n_events, "reps": reps,
            "per_event": "1 ziggurat normal, 2 exp, 1 exponential (-ln U) from xoshiro256**, no bookkeeping"}
