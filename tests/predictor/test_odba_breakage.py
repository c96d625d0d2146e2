"""Breakage in the ODBA with a strength threshold (both engines), and the two breakage-rate definitions."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from predictor import comminution as cm
from predictor import odba
from predictor.layout import parse_layout
from predictor.machine_functions import parse_machine_functions

from test_odba import ENGINES, StubFlow, layout_table, material, mf_table  # noqa: E402  (helpers only)


def threshold_material(F50=300.0, F_min=100.0, fatigue=0.0, **kw):
    """The test_odba material with a strength threshold F_min(d) = F_min (d/10 mm)^2."""
    mat = material(F50=F50, fatigue=fatigue, **kw)
    return replace(mat, comminution=replace(mat.comminution, kalman=replace(
        mat.comminution.kalman, strength_threshold_N=F_min)))


@pytest.mark.skipif(not odba.HAVE_NUMBA, reason="numba not installed")
def test_compiled_impact_applies_the_threshold_like_the_comminution_module():
    """The kernel's P (hence t10) is the thresholded log-logistic of predictor.comminution."""
    mat = threshold_material(F50=300.0, F_min=150.0, fatigue=0.2)
    model = cm.comminution_model(mat)
    code, cpar = odba._comminution_params(model)
    rng = np.random.default_rng(1)
    n = 2000
    d = rng.uniform(1e-3, 1e-2, n)
    st = model.initial_state(rng, d)
    assert np.all(st[:, 0] >= model.F_min_N(d))          # no strength below the threshold
    v = rng.uniform(0.5, 40.0, n)
    pd = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(1e-3, 1e-2, n))
    broke, st2, P = model.impact(rng, d, st, v, pd)
    assert 0 < broke.sum() < n
    for i in range(n):
        K1, F50 = odba._k_consts(code, cpar, d[i])
        b, a0, _a1, p = odba._k_impact(code, cpar, d[i], st[i, 0], st[i, 1], v[i], np.log(v[i]), pd[i], K1, F50)
        assert b == broke[i]
        assert a0 == pytest.approx(st2[i, 0], rel=1e-12)
        if b:
            assert p == pytest.approx(P[i], rel=1e-12, abs=1e-300)
    # the threshold matters: without it the broken events would have another P (t10): smaller
    # above F50, larger below
    F = model.equivalent_force_N(d, v, pd)
    nothr = cm.loglogistic_breakage_probability(F, model.F50_N(d), 2.5)
    lo = broke & (F < model.F50_N(d))
    assert lo.sum() > 10 and np.all(nothr[lo] > P[lo])
    assert np.all(nothr[broke & ~lo] < P[broke & ~lo])


def test_breakage_probability_zero_below_the_threshold():
    """P_b per impact at 0.1, 1, 5, 20 m/s: zero while F_eq <= F_min, rising above."""
    mat = threshold_material(F50=1200.0, F_min=400.0)
    model = cm.KalmanModel(mat)
    d = np.full(4, 0.01)
    v = np.array([0.1, 1.0, 5.0, 20.0])
    F = model.equivalent_force_N(d, v)
    P = cm.loglogistic_breakage_probability(F, model.F50_N(d), 2.5, model.F_min_N(d))
    # Hertz: F ~ v^1.2 (230 N at 5 m/s, 1220 N at 20 m/s for a 10 mm particle); F_min = 400 N between
    assert F[2] < 400.0 < F[3]
    assert np.all(P[:3] == 0.0) and P[3] > 0.0
    # a particle population hit once at each speed: no breakage at all below the threshold
    rng = np.random.default_rng(2)
    n = 100_000
    for vi, Pi in zip(v, P):
        st = model.initial_state(rng, np.full(n, 0.01))
        broke, _, _ = model.impact(rng, np.full(n, 0.01), st, np.full(n, vi), None)
        if Pi == 0.0:
            assert not broke.any()
        else:
            assert broke.mean() == pytest.approx(Pi, abs=4 * np.sqrt(Pi * (1 - Pi) / n))


@pytest.mark.skipif(not odba.HAVE_NUMBA, reason="numba not installed")
def test_engines_agree_statistically_with_a_threshold_material(line, mf):
    """Same line, a material whose threshold is close to its median strength (F_min 500 N, F50 600 N
    at 10 mm): both engines give the same breakage rates and outlet PSD within Monte Carlo error. The
    PSD resolves the fragments (edges 1, 2, 4 mm below the feed), whose t10 follows P of the breaking
    impact: with the kernel's P ignoring the threshold, the 2-4 mm class differed by 15 standard
    errors (and < 1 mm by 7), with it by < 1."""
    mat = threshold_material(F50=600.0, F_min=500.0)
    flow = StubFlow(line)
    out = {}
    for eng in ("numpy", "numba"):
        rs = [odba.run_odba(line, flow, mf, mat, n_particles=2000, seed=s, engine=eng,
                            psd_edges_m=[1e-3, 2e-3, 4e-3, 6e-3, 8e-3]) for s in range(6)]
        out[eng] = {k: np.array([getattr(r, k) for r in rs])
                    for k in ("breakage_rate", "breakage_rate_sieve", "breakage_rate_lineage", "sieve_loss")}
        out[eng]["psd"] = np.array([r.outlet_mass_fractions for r in rs])
    assert out["numpy"]["breakage_rate"].mean() > 0.02   # the threshold leaves breakage to compare
    for k in out["numpy"]:
        a, b = out["numpy"][k], out["numba"][k]
        se = np.sqrt(a.var(axis=0, ddof=1) / len(a) + b.var(axis=0, ddof=1) / len(b)) + 1e-9
        assert np.all(np.abs(a.mean(axis=0) - b.mean(axis=0)) < 4 * se + 1e-3), k


@pytest.mark.parametrize("engine", ENGINES)
def test_no_breakage_when_every_impact_is_below_the_threshold(engine):
    """Wall impacts at a median 3 m/s (lognormal, sigma 0.3) on 5 mm particles; F_min set at the
    force of a 60 m/s impact (10 sigma above the median): not one breakage, while the same material
    without a threshold breaks."""
    tab = mf_table()
    tab["correlations"]["straight"]["wall"]["impact_velocity"]["params"]["sigma_ln"]["coef"] = 0.3
    tab["correlations"]["straight"].pop("particle")
    mf = parse_machine_functions(tab, "mf.json")
    lay = parse_layout(layout_table(straights=(20.0,), edges=(0.005, 0.0050001), w=(1.0,)), "s.toml")
    flow = StubFlow(lay, u_p=10.0)
    base = material(F50=250.0, fatigue=0.0)
    km = cm.KalmanModel(base)
    F60 = float(km.equivalent_force_N(np.array([0.005]), np.array([60.0]))[0])
    F_min_ref = F60 / 0.5 ** 2          # F_min(d) = F_min,ref (d/10 mm)^2
    thr = threshold_material(F50=F_min_ref * 1.5, F_min=F_min_ref)
    r = odba.run_odba(lay, flow, mf, thr, n_particles=3000, seed=4, stations_m=[], engine=engine)
    assert r.impacts_wall.sum() > 3000 * 4      # ~6 impacts per particle were tried
    assert r.breakage_events.sum() == 0
    assert r.breakage_rate_lineage == 0.0 and r.breakage_rate_sieve == 0.0 and r.breakage_rate == 0.0
    # the same strength law without its threshold does break at these impacts
    nothr = material(F50=F_min_ref * 0.15, fatigue=0.0)   # ~1.4 % per impact at the median
    r0 = odba.run_odba(lay, flow, mf, nothr, n_particles=3000, seed=4, stations_m=[], engine=engine)
    assert r0.breakage_rate_lineage > 0.0


@pytest.fixture(scope="module")
def mf():
    return parse_machine_functions(mf_table(), "mf.json")


@pytest.fixture(scope="module")
def line():
    return parse_layout(layout_table(), "line.toml")


@pytest.mark.parametrize("engine", ENGINES)
def test_two_breakage_rate_definitions(engine, mf):
    """sieve (the rig's: feed mass that left the feed size range) vs lineage (feed mass whose
    particle ever broke). The sieve rate is the outlet's mass fraction in the fines bin below the
    lowest feed edge; every such particle broke, so sieve <= lineage; with a wide feed class a broken
    particle's residual fragment often stays in the range, so sieve < lineage there, while for a
    narrow class (9.9-10 mm, as on the rig but narrower) the two nearly coincide."""
    mat = material(F50=300.0)
    wide = parse_layout(layout_table(edges=(0.002, 0.008), w=(1.0,)), "w.toml")
    narrow = parse_layout(layout_table(edges=(0.0099, 0.01), w=(1.0,)), "n.toml")
    rw = odba.run_odba(wide, StubFlow(wide), mf, mat, n_particles=1500, seed=1, engine=engine)
    rn = odba.run_odba(narrow, StubFlow(narrow), mf, mat, n_particles=1500, seed=1, engine=engine)
    for r in (rw, rn):
        assert r.breakage_rate == r.breakage_rate_lineage                 # the old key, unchanged
        assert r.breakage_rate_sieve == pytest.approx(r.outlet_mass_fractions[0], rel=1e-12)
        assert r.breakage_rate_sieve == pytest.approx(r.sieve_loss, rel=1e-12)   # mass is conserved
        assert 0.0 < r.breakage_rate_sieve <= r.breakage_rate_lineage + 1e-12
        dct = r.to_dict()
        assert dct["breakage_rate_sieve"] == r.breakage_rate_sieve
        assert dct["breakage_rate_lineage"] == r.breakage_rate_lineage
    # wide class: about 0.90 over seeds 1-6 (both engines, sd 0.005 between seeds); well below 1
    assert rw.breakage_rate_sieve < 0.95 * rw.breakage_rate_lineage
    assert rn.breakage_rate_sieve > 0.97 * rn.breakage_rate_lineage
