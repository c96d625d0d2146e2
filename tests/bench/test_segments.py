"""bench.segments: per-segment statistics of a kept CFD-DEM run, checked on a synthetic log whose
laws are known (fitting.synthetic)."""
from __future__ import annotations

import numpy as np
import pytest

from bench.segments import _cfd_dem_segments
from fitting.synthetic import SyntheticCase, default_truth, law, write_case


def test_segment_counts_are_the_true_rates_times_the_passage_time(tmp_path):
    """Straight 0 of a synthetic elbow: wall impacts per particle passing = true rate x L / v (the
    slow resting contacts below the censor threshold left out), per size class within 4 sigma; the
    particles after the bend are slowed by the velocity ratio, so the solids fraction there is the
    upstream one over that ratio (within 3 %: the logging window starts while the line fills)."""
    truth = default_truth()
    case = SyntheticCase(name="seg", u_gas_mps=20.0, particles_per_class=800, truth=truth, feed_time_s=3.0,
                         log_start_s=0.8)
    log = write_case(tmp_path / "run", case, seed=3)
    edges = np.asarray(case.edges_m, float)
    rows, _ = _cfd_dem_segments(log.parent, edges)
    d = np.sqrt(edges[:-1] * edges[1:])
    v = case.slip * case.u_gas_mps
    want = law(truth["straight"]["wall"]["rate_per_s"], case.u_gas_mps, d) * case.straight_length_m / v
    for k in range(d.size):
        r = next(r for r in rows if r["segment"] == 0 and r["class"] == k)
        n_pass = 800 * (3.0 - 0.8 - case.straight_length_m / v) / 3.0
        assert r["wall_per_particle"] == pytest.approx(want[k], abs=4 * np.sqrt(want[k] / n_pass))
        assert r["kind"] == "straight"
    eta = law(truth["velocity_ratio"], case.u_gas_mps, d, case.deflection_deg)
    phi = {r["segment"]: r["solids_fraction"] for r in rows}
    assert phi[2] / phi[0] == pytest.approx(float(np.mean(1.0 / eta)), rel=0.03)
    assert next(r for r in rows if r["segment"] == 1)["kind"] == "bend"
