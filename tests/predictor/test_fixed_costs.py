"""The fixed costs per run, segment and chunk cut in issue #22 without changing a number: the
residence-time table built once per flow and reused by the next seeds (a cache hit, the same
bytes as a table built anew, a new table when the flow's arrays change in place), and a
SegmentLaws cache equal to the direct powers. No wall-clock assertions."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from predictor import odba
from predictor.forecast import forecast, solve_line_flow
from predictor.layout import load_layout
from predictor.machine_functions import load_machine_functions
from predictor.material import load_material

REPO = Path(__file__).resolve().parents[2]
ENGINES = ["numpy", "numba"] if odba.HAVE_NUMBA else ["numpy"]


@pytest.fixture(scope="module")
def elbow():
    mat = load_material(REPO / "data/materials/gangue.toml")
    mf = load_machine_functions(REPO / "data/machine_functions/gangue_elbow.json")
    lay = load_layout(REPO / "examples/demo_elbow.toml")
    return lay, solve_line_flow(lay, mat, mf), mf, mat


def _table_arrays(t):
    return [t.F, t.Sinv, t.U, t.A, t.T0, t.DT, t.Fflat, t.Sflat, t.npts, t.off, t.ds]


def test_residence_table_built_once_per_flow(elbow):
    lay, flow, _mf, _mat = elbow
    edges = lay.centreline().s_edges_m
    odba._TABLE_CACHE.clear()
    built, reused = odba.TABLE_STATS["built"], odba.TABLE_STATS["reused"]
    t1 = odba.residence_table(flow, edges)
    t2 = odba.residence_table(flow, edges)
    assert t2 is t1
    assert odba.TABLE_STATS["built"] == built + 1 and odba.TABLE_STATS["reused"] == reused + 1
    fresh = odba.ResidenceTable(flow, edges)  # the cached one has the bytes of one built anew
    for a, b in zip(_table_arrays(t1), _table_arrays(fresh)):
        assert a.tobytes() == b.tobytes()


def test_residence_table_rebuilt_when_the_flow_changes(elbow):
    lay, flow, _mf, _mat = elbow
    edges = lay.centreline().s_edges_m
    odba._TABLE_CACHE.clear()
    t1 = odba.residence_table(flow, edges)
    assert odba.residence_table(flow, edges.copy()) is t1
    import dataclasses

    other = dataclasses.replace(flow, u_p_mps=flow.u_p_mps * 1.01)  # another flow object and other numbers
    t2 = odba.residence_table(other, edges)
    assert t2 is not t1 and t2.F.tobytes() != t1.F.tobytes()
    old = flow.u_g_mps.copy()
    try:  # the same object changed in place: not the stale table
        flow.u_g_mps[:] = old * 1.05
        t3 = odba.residence_table(flow, edges)
        assert t3 is not t1 and t3.U.tobytes() != t1.U.tobytes()
    finally:
        flow.u_g_mps[:] = old
    odba._TABLE_CACHE.clear()


def test_a_flow_of_another_kind_is_not_cached(elbow):
    lay, flow, _mf, _mat = elbow

    class Wrapped:  # delegates to the flow: same numbers, but not a FlowSolution
        def __getattr__(self, name):
            return getattr(flow, name)

    w = Wrapped()
    edges = lay.centreline().s_edges_m
    built = odba.TABLE_STATS["built"]
    a, b = odba.residence_table(w, edges), odba.residence_table(w, edges)
    assert a is not b and odba.TABLE_STATS["built"] == built + 2
    assert a.F.tobytes() == odba.ResidenceTable(flow, edges).F.tobytes()


@pytest.mark.parametrize("engine", ENGINES)
def test_seeds_reuse_the_table_and_keep_their_bytes(elbow, engine):
    """A forecast's second seed takes the first one's table; each seed's result is the bytes of
    that seed run alone on a cold cache."""
    lay, flow, mf, mat = elbow
    odba._TABLE_CACHE.clear()
    reused = odba.TABLE_STATS["reused"]
    fc = forecast(lay, mat, mf, n_particles=300, seeds=[3, 4], engine=engine, override_regime=True, quiet=True,
                  threads=1)
    assert odba.TABLE_STATS["reused"] >= reused + 1
    for r in fc.runs:
        odba._TABLE_CACHE.clear()
        cold = odba.run_odba(lay, fc.flow, mf, mat, n_particles=300, seed=r.seed, engine=engine,
                             bend_model=fc.summary["settings"]["bend_model"])
        assert repr(cold.to_dict()) == repr(r.to_dict())


def test_segment_law_cache_equals_the_direct_powers(elbow):
    _lay, _flow, mf, _mat = elbow
    d = np.geomspace(0.5e-3, 12e-3, 257)
    for sk, th in (("straight", 90.0), ("bend", 90.0), ("bend", 45.0)):
        laws = odba.SegmentLaws(mf, sk, th)
        got = laws.base(d)
        want = np.ones((d.size, odba.N_CACHE))
        x = d / 1e-3
        for j, _vf, vt, _wf, wt in laws.kinds.values():
            for c, (coef, ed, _eu) in enumerate(vt):
                want[:, 4 * j + c] = coef * x ** ed
            for c, (coef, ed, _eu) in enumerate(wt):
                want[:, 4 * j + 2 + c] = coef * x ** ed
        assert got.tobytes() == want.tobytes()


def test_the_table_goes_with_its_flow(elbow):
    import dataclasses
    import gc

    lay, flow, _mf, _mat = elbow
    odba._TABLE_CACHE.clear()
    other = dataclasses.replace(flow)
    odba.residence_table(other, lay.centreline().s_edges_m)
    assert id(other) in odba._TABLE_CACHE
    fid = id(other)
    del other
    gc.collect()
    assert fid not in odba._TABLE_CACHE
