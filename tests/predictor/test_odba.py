"""Monte Carlo ODBA: mass balance, determinism, Monte Carlo error scaling, collision statistics."""
from __future__ import annotations


import numpy as np
import pytest
from scipy import stats

from predictor import odba
from predictor.layout import parse_layout
from predictor.machine_functions import parse_machine_functions
from predictor.material import parse_material

ALPHA_REF = 0.01
ENGINES = ["numpy", "numba"] if odba.HAVE_NUMBA else ["numpy"]
U_G = 25.0


def _law(coef, exp_u=0.0, exp_d=0.0, exp_theta=0.0):
    return {"coef": coef, "exp_u": exp_u, "exp_d": exp_d, "exp_theta": exp_theta}


def _collision(v_median, sigma, rate):
    return {"impact_velocity": {"family": "lognormal", "params": {"median_mps": _law(v_median),
                                                                  "sigma_ln": _law(sigma)}},
            "waiting_time": {"family": "exponential", "params": {"rate_per_s": _law(rate)}}}


def mf_table(cpp=1.5):
    """Synthetic machine functions: constant laws so expected counts are known exactly."""
    bend_wall = _collision(12.0, 0.3, 40.0)
    if cpp is not None:
        bend_wall["collisions_per_passage"] = _law(cpp)
    return {"format_version": 1, "kind": "machine_functions", "provenance": {"synthetic": True},
            "size_classes_m": [0.002, 0.01], "fitted_range": {"u_gas_mps": [10.0, 40.0]},
            "reference_solids_fraction": ALPHA_REF,
            "correlations": {"straight": {"wall": _collision(3.0, 0.5, 3.0), "particle": _collision(1.5, 0.6, 1.0)},
                             "bend": {"wall": bend_wall, "particle": _collision(4.0, 0.5, 20.0)}}}


def layout_table(straights=(10.0, 5.0), edges=(0.004, 0.006, 0.008), w=(0.5, 0.5)):
    segs = [{"kind": "straight", "length_m": straights[0], "inclination_deg": 0.0}]
    for L in straights[1:]:
        segs.append({"kind": "bend", "deflection_deg": 90.0, "radius_over_D": 2.0, "plane": "horizontal"})
        segs.append({"kind": "straight", "length_m": L})
    return {"format_version": 1, "name": "test line", "pipe": {"diameter_m": 0.05},
            "gas": {"superficial_velocity_mps": U_G, "pressure_Pa": 101325.0},
            "solids": {"mass_flow_kgps": 0.5, "psd": {"edges_m": list(edges), "mass_fractions": list(w)}},
            "segments": segs}


def material(model="kalman", F50=600.0, tn=(2, 4, 10, 25, 50, 75), min_frag=5e-5, fatigue=0.05):
    return parse_material({
        "format_version": 1, "name": "test", "density_kgpm3": 2300.0, "youngs_modulus_Pa": 2.5e10,
        "poisson_ratio": 0.25,
        "wall": {"density_kgpm3": 7800.0, "youngs_modulus_Pa": 2.0e11, "poisson_ratio": 0.3},
        "comminution": {"model": model,
                        "kalman": {"strength_F50_N": F50, "strength_d_ref_m": 0.01, "strength_size_exponent": 2.0,
                                   "strength_shape": 2.5, "equivalence": "hertz", "equivalence_prefactor": 0.3,
                                   "fatigue_coefficient": fatigue, "fatigue_exponent": 2.0},
                        "vogel_peukert": {"f_mat_kg_per_Jm": 0.9, "x_w_min_Jm_per_kg": 0.12},
                        "breakage": {"t10_max": 0.4, "tn_family": list(tn), "min_fragment_d_m": min_frag}}},
        "material.toml")


class StubFlow:
    """Uniform flow with the FlowSolution attributes and methods the ODBA uses."""

    def __init__(self, layout, u_p=10.0, alpha_s=ALPHA_REF, u_g=U_G, u_p_of_s=None):
        cl = layout.centreline()
        self.s_m = cl.s_edges_m.astype(float)
        self.segment_index = np.r_[np.arange(len(cl.segments)), len(cl.segments) - 1]
        self.u_g_mps = np.full(self.s_m.size, u_g)
        self.d_class_m = np.asarray(layout.solids.psd.mid_m)
        self.u_p_mps = np.full((self.d_class_m.size, self.s_m.size), u_p)
        self.alpha_s = np.full(self.s_m.size, alpha_s)
        self.bend_inlet_u_g_mps = {i: u_g for i, g in enumerate(cl.segments) if g.kind == "bend"}
        self._u_p, self._u_g, self._a = u_p, u_g, alpha_s
        self._u_p_of_s = u_p_of_s

    def particle_velocity(self, d_m, s_m):
        d, s = np.broadcast_arrays(np.asarray(d_m, float), np.asarray(s_m, float))
        if self._u_p_of_s is not None:
            return self._u_p_of_s(s)
        return np.full(d.shape, self._u_p)

    def gas_velocity(self, s_m):
        return np.full(np.shape(s_m), self._u_g)

    def solids_fraction(self, s_m):
        return np.full(np.shape(s_m), self._a)


@pytest.fixture(scope="module")
def mf():
    return parse_machine_functions(mf_table(), "mf.json")


@pytest.fixture(scope="module")
def line():
    return parse_layout(layout_table(), "line.toml")


def test_feed_sample_reproduces_mass_fractions():
    rng = np.random.default_rng(0)
    edges, w = [0.002, 0.004, 0.008], [0.3, 0.7]
    d = odba.feed_sample(rng, edges, w, 100_000)
    mass = d ** 3
    frac = np.array([mass[(d >= a) & (d < b)].sum() for a, b in zip(edges[:-1], edges[1:])]) / mass.sum()
    np.testing.assert_allclose(frac, w, atol=0.003)
    assert d.size == 100_000 and d.min() >= 0.002 and d.max() <= 0.008


@pytest.mark.parametrize("engine", ENGINES)
def test_mass_conserved_through_many_breakages(line, mf, engine):
    weak = material(F50=0.5, tn=(2, 4, 10), fatigue=0.5)
    flow = StubFlow(line)
    r = odba.run_odba(line, flow, mf, weak, n_particles=300, seed=3, engine=engine, fines_d_m=4e-4, stations_m=np.arange(0, 20, 0.5))
    assert r.breakage_events.sum() > 5 * r.n_feed  # parents broke, then their fragments broke again
    assert r.breakage_rate == 1.0
    assert abs(r.mass_balance_rel_error) < 1e-12
    np.testing.assert_allclose(r.psd_mass_kg.sum(axis=1), r.feed_mass_kg, rtol=1e-12, atol=0)
    assert r.psd_mass_fractions[-1, 0] > 0.5  # most mass ends below the feed range


@pytest.mark.parametrize("engine", ENGINES)
def test_breakage_off_keeps_psd(line, mf, engine):
    r = odba.run_odba(line, StubFlow(line), mf, material(F50=0.5), n_particles=500, seed=1, breakage=False,
                      engine=engine)
    assert np.all(r.psd_mass_kg == r.psd_mass_kg[0])
    assert r.breakage_rate == 0.0 and r.sieve_loss == 0.0 and r.breakage_events.sum() == 0
    assert r.collisions_total.sum() > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_same_seed_same_result(line, mf, engine):
    kw = dict(n_particles=400, stations_m=[2.0, 7.0], engine=engine)
    a = odba.run_odba(line, StubFlow(line), mf, material(F50=100.0), seed=7, **kw).to_dict()
    b = odba.run_odba(line, StubFlow(line), mf, material(F50=100.0), seed=7, **kw).to_dict()
    c = odba.run_odba(line, StubFlow(line), mf, material(F50=100.0), seed=8, **kw).to_dict()
    assert repr(a) == repr(b)
    assert a["psd_mass_kg"] != c["psd_mass_kg"]


@pytest.mark.skipif(not odba.HAVE_NUMBA, reason="numba not installed")
def test_same_bytes_for_any_thread_count(line, mf, monkeypatch):
    """Every particle draws from its own stream and sums into its own output row, so the compiled
    engine gives the same result whether a batch runs in one block or split across threads."""
    monkeypatch.setattr(odba, "_BLOCK_MIN", 16)   # split even this small batch
    kw = dict(n_particles=600, stations_m=[2.0, 7.0], engine="numba", seed=3)
    runs = [odba.run_odba(line, StubFlow(line), mf, material(F50=100.0), threads=t, **kw) for t in (1, 2, 3)]
    dicts = [repr(r.to_dict()) for r in runs]
    assert runs[0].breakage_rate > 0.0
    assert dicts[0] == dicts[1] == dicts[2]


@pytest.mark.parametrize("engine", ENGINES)
def test_monte_carlo_error_scales_as_inverse_sqrt_n(line, mf, engine):
    """The breakage rate is a mean over independent particles, so its standard deviation over seeds
    falls as 1/sqrt(N): 16x the particles, a quarter of the spread. The sample spreads s of n seeds
    scatter with var(ln s) = (2 / (n - 1) + kappa / n) / 4 (delta method; kappa the excess kurtosis
    of the rates over seeds, 0 for normal ones, where the ratio of variances is F(n-1, n-1)); the
    ratio of two independent ones is tested at 3.29 sigma (99.9 %, two-sided). 256 seeds: about
    3.2-5.0, where 48 seeds allowed 2.6-6.2."""
    mat = material(F50=1500.0)  # breakage rate about 0.15
    flow = StubFlow(line)
    seeds = range(256)

    def rates(n):
        return np.array([odba.run_odba(line, flow, mf, mat, n_particles=n, seed=s, stations_m=[], engine=engine).breakage_rate
                         for s in seeds])

    lo, hi = rates(50), rates(800)
    assert 0.05 < hi.mean() < 0.95  # a breakage rate with room to vary
    var_ln_s = [(2.0 / (len(seeds) - 1) + max(stats.kurtosis(r), 0.0) / len(seeds)) / 4.0 for r in (lo, hi)]
    half = 3.29 * np.sqrt(sum(var_ln_s))
    ratio = lo.std(ddof=1) / hi.std(ddof=1)
    assert abs(np.log(ratio / 4.0)) < half, (ratio, 4.0 * np.exp(-half), 4.0 * np.exp(half))
    assert half < 0.25   # the test can tell 4 from 3 or 5


@pytest.mark.parametrize("engine", ENGINES)
def test_wall_collisions_in_straight_match_rate_times_residence_time(mf, engine):
    lay = parse_layout(layout_table(straights=(20.0,)), "straight.toml")
    flow = StubFlow(lay, u_p=10.0)  # residence time 2 s
    n = 4000
    r = odba.run_odba(lay, flow, mf, material(), n_particles=n, seed=2, breakage=False, engine=engine,
                      stations_m=np.arange(0.0, 20.0, 0.7))
    expect_w = 3.0 * 2.0  # rate 3/s (straight wall law) x 2 s
    expect_p = 1.0 * 2.0
    assert r.collisions_wall_mean[-1] == pytest.approx(expect_w, abs=4 * np.sqrt(expect_w / n))
    assert r.collisions_particle_mean[-1] == pytest.approx(expect_p, abs=4 * np.sqrt(expect_p / n))
    # linear growth along the line, station by station
    np.testing.assert_allclose(r.collisions_wall_mean, 3.0 * r.stations_m / 10.0, atol=0.1)
    assert r.impacts_wall.sum() / n == pytest.approx(expect_w, abs=4 * np.sqrt(expect_w / n))  # number mean
    v_mean = 3.0 * np.exp(0.5 ** 2 / 2)  # lognormal mean
    assert np.nanmean(r.mean_impact_velocity_wall_mps[1:]) == pytest.approx(v_mean, rel=0.03)


@pytest.mark.parametrize("engine", ENGINES)
def test_collision_positions_follow_residence_time_in_accelerating_flow(mf, engine):
    """u_p = 5 + s m/s: residence time to s is ln((5 + s)/5); wall collisions per particle up to
    station s must be rate x that time (checks the time <-> position tables)."""
    lay = parse_layout(layout_table(straights=(20.0,)), "straight.toml")
    flow = StubFlow(lay, u_p_of_s=lambda s: 5.0 + s)
    n = 4000
    st = np.array([1.0, 3.0, 8.0, 14.0])
    r = odba.run_odba(lay, flow, mf, material(), n_particles=n, seed=11, breakage=False, stations_m=st,
                      engine=engine)
    t = np.log((5.0 + r.stations_m) / 5.0)
    np.testing.assert_allclose(r.collisions_wall_mean, 3.0 * t, atol=4 * np.sqrt(3.0 * t.max() / n) + 1e-3)


@pytest.mark.parametrize("engine", ENGINES)
def test_pp_collision_rate_doubles_with_solids_fraction(mf, engine):
    lay = parse_layout(layout_table(straights=(20.0,)), "straight.toml")
    kw = dict(n_particles=4000, seed=5, breakage=False, stations_m=[], engine=engine)
    r1 = odba.run_odba(lay, StubFlow(lay, alpha_s=ALPHA_REF), mf, material(), **kw)
    r2 = odba.run_odba(lay, StubFlow(lay, alpha_s=2 * ALPHA_REF), mf, material(), **kw)
    assert r1.collisions_particle_mean[-1] == pytest.approx(2.0, rel=0.05)
    assert r2.collisions_particle_mean[-1] / r1.collisions_particle_mean[-1] == pytest.approx(2.0, rel=0.06)
    assert r2.collisions_wall_mean[-1] == pytest.approx(r1.collisions_wall_mean[-1], rel=0.05)


@pytest.mark.parametrize("engine", ENGINES)
def test_bend_wall_impacts_per_passage(line, engine):
    n = 4000
    kw = dict(n_particles=n, seed=4, breakage=False, engine=engine)
    mf_cpp = parse_machine_functions(mf_table(cpp=1.5), "mf.json")
    r = odba.run_odba(line, StubFlow(line), mf_cpp, material(), **kw)
    cl = line.centreline()
    j0 = np.flatnonzero(np.isclose(r.stations_m, cl.s_edges_m[1]))[0]
    j1 = np.flatnonzero(np.isclose(r.stations_m, cl.s_edges_m[2]))[0]
    in_bend = r.collisions_wall_mean[j1] - r.collisions_wall_mean[j0]
    assert in_bend == pytest.approx(1.5, abs=4 * np.sqrt(1.5 / n))
    # without the per-passage law the bend uses its waiting time: rate 40/s x residence time
    mf_wait = parse_machine_functions(mf_table(cpp=None), "mf.json")
    r2 = odba.run_odba(line, StubFlow(line), mf_wait, material(), **kw)
    t_bend = (cl.s_edges_m[2] - cl.s_edges_m[1]) / 10.0
    in_bend2 = r2.collisions_wall_mean[j1] - r2.collisions_wall_mean[j0]
    # the station means are mass-weighted: a Poisson count's mean over n particles of masses m has
    # the variance lambda sum m^2 / (sum m)^2 = lambda / n_eff
    m = odba.feed_sample(np.random.default_rng(0), line.solids.psd.edges_m, line.solids.psd.mass_fractions, n) ** 3
    n_eff = m.sum() ** 2 / (m ** 2).sum()
    assert in_bend2 == pytest.approx(40.0 * t_bend, abs=4 * np.sqrt(40.0 * t_bend / n_eff))


@pytest.mark.parametrize("engine", ENGINES)
def test_weibull_waits_keep_elapsed_time_across_segments(engine):
    """A Weibull renewal process split into many short segments must give the same count as
    one long segment (elapsed time kept, residual drawn conditionally)."""
    tab = mf_table()
    tab["correlations"]["straight"]["wall"]["waiting_time"] = {
        "family": "weibull", "params": {"scale_s": _law(0.3), "shape": _law(2.5)}}
    tab["correlations"]["straight"].pop("particle")
    tab["correlations"]["bend"].pop("particle")
    tab["correlations"]["bend"]["wall"].pop("collisions_per_passage")
    tab["correlations"]["bend"]["wall"]["impact_velocity"]["params"]["median_mps"] = _law(1.0)
    mf = parse_machine_functions(tab, "mf.json")
    one = parse_layout(layout_table(straights=(12.0,)), "one.toml")
    # many straights in a row (the bends between them are tiny and have no wall law effect at
    # a rate of ~0): build 6 straights with restated inclination instead
    t = layout_table(straights=(12.0,))
    t["segments"] = [{"kind": "straight", "length_m": 2.0, "inclination_deg": 0.0} for _ in range(6)]
    many = parse_layout(t, "many.toml")
    kw = dict(n_particles=6000, seed=9, breakage=False, stations_m=[], engine=engine)
    r1 = odba.run_odba(one, StubFlow(one), mf, material(), **kw)
    r6 = odba.run_odba(many, StubFlow(many), mf, material(), **kw)
    assert r6.collisions_wall_mean[-1] == pytest.approx(r1.collisions_wall_mean[-1], rel=0.03)


@pytest.mark.parametrize("family,params,dist", [
    ("weibull", {"scale_s": 1.0, "shape": 2.0}, stats.weibull_min(c=2.0, scale=1.0)),
    ("gamma", {"shape": 2.5, "scale_s": 0.4}, stats.gamma(a=2.5, scale=0.4))])
@pytest.mark.parametrize("speedup", [1.0, 2.0])
def test_residual_wait_is_conditional(family, params, dist, speedup):
    tab = mf_table()
    tab["correlations"]["straight"]["wall"]["waiting_time"] = {
        "family": family, "params": {k: _law(v) for k, v in params.items()}}
    mf = parse_machine_functions(tab, "mf.json")
    rng = np.random.default_rng(0)
    n = 200_000
    d = np.full(n, 0.005)
    e = 0.5
    res = odba._residual_wait(rng, mf, "straight", "wall", d, 25.0, 90.0, np.full(n, e), speedup)
    # time runs 'speedup' times faster: P(T' > e + x | T' > e) = sf(g (e + x)) / sf(g e)
    for x in (0.1, 0.3, 0.8):
        expect = dist.sf(speedup * (e + x)) / dist.sf(speedup * e)
        assert np.mean(res > x) == pytest.approx(expect, abs=0.004)


def test_progress_bar_runs(line, mf, capsys):
    r = odba.run_odba(line, StubFlow(line), mf, material(), n_particles=50, seed=0, progress=True)
    assert r.n_feed == 50


@pytest.mark.parametrize("engine", ENGINES)
def test_vogel_peukert_model_runs_and_conserves_mass(line, mf, engine):
    mat = material(model="vogel_peukert")
    r = odba.run_odba(line, StubFlow(line), mf, mat, n_particles=500, seed=0, fines_d_m=1e-4, engine=engine)
    assert r.model == "vogel_peukert"
    assert 0.0 < r.breakage_rate < 1.0
    assert abs(r.mass_balance_rel_error) < 1e-12


def test_run_odba_seeds_gives_mean_and_band(line, mf):
    mean, ci = odba.run_odba_seeds(line, StubFlow(line), mf, material(F50=150.0), seeds=[0, 1, 2],
                                   n_particles=300, stations_m=[])
    assert 0.0 < mean["breakage_rate"] < 1.0 and ci["breakage_rate"] > 0.0
    assert np.asarray(mean["outlet_mass_fractions"]).sum() == pytest.approx(1.0)


def test_stations_frame_columns(line, mf):
    r = odba.run_odba(line, StubFlow(line), mf, material(), n_particles=200, seed=0, station_spacing_m=2.0)
    df = r.stations_frame()
    assert df["s_m"].iloc[0] == 0.0 and df["s_m"].iloc[-1] == pytest.approx(line.centreline().length_m)
    assert [c for c in df.columns if c.startswith("mass_frac_")] == ["mass_frac_0-4mm", "mass_frac_4-6mm", "mass_frac_6-8mm"]
    np.testing.assert_allclose(df[[c for c in df.columns if c.startswith("mass_frac_")]].sum(axis=1), 1.0)


@pytest.mark.parametrize("vfam,wfam", [("lognormal", "exponential"), ("weibull", "weibull"), ("gamma", "gamma")])
def test_cached_segment_laws_sample_like_machine_functions(vfam, wfam):
    tab = mf_table()
    v = {"lognormal": {"median_mps": _law(0.5, 1.0, -0.2, 0.3), "sigma_ln": _law(0.4, 0.0, 0.1)},
         "weibull": {"scale_mps": _law(0.5, 1.0, -0.2, 0.3), "shape": _law(2.0, 0.1)},
         "gamma": {"shape": _law(3.0, 0.0, 0.2), "scale_mps": _law(0.2, 1.0, -0.2, 0.3)}}[vfam]
    w = {"exponential": {"rate_per_s": _law(1.2, 1.0, -0.3, 0.5)},
         "weibull": {"scale_s": _law(0.1, -1.0, 0.2), "shape": _law(1.5)},
         "gamma": {"shape": _law(2.0), "scale_s": _law(0.05, -1.0, 0.3, 0.2)}}[wfam]
    tab["correlations"]["bend"]["particle"] = {"impact_velocity": {"family": vfam, "params": v},
                                               "waiting_time": {"family": wfam, "params": w}}
    mf = parse_machine_functions(tab, "mf.json")
    laws = odba.SegmentLaws(mf, "bend", 60.0)
    d = np.geomspace(1e-3, 1e-2, 1000)
    u = np.linspace(15.0, 35.0, 1000)
    base = laws.base(d)
    a = laws.velocity(np.random.default_rng(1), "particle", d, base, u)
    b = mf.sample_impact_velocity(np.random.default_rng(1), "bend", "particle", d, u, 60.0)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    a = laws.wait(np.random.default_rng(2), "particle", d, base, u)
    b = mf.sample_waiting_time(np.random.default_rng(2), "bend", "particle", d, u, 60.0)
    np.testing.assert_allclose(a, b, rtol=1e-12)


@pytest.mark.skipif(not odba.HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("model,equivalence", [("kalman", "hertz"), ("kalman", "power_law"), ("vogel_peukert", "hertz")])
def test_compiled_impact_matches_comminution_module(model, equivalence):
    from dataclasses import replace

    from predictor.comminution import comminution_model

    mat = material(model=model, F50=300.0, fatigue=0.2)
    if equivalence == "power_law":
        mat = replace(mat, comminution=replace(mat.comminution, kalman=replace(
            mat.comminution.kalman, equivalence="power_law", equivalence_power_a_N=3.0)))
    cm = comminution_model(mat)
    code, cpar = odba._comminution_params(cm)
    rng = np.random.default_rng(0)
    n = 500
    d = rng.uniform(1e-3, 1e-2, n)
    st = cm.initial_state(rng, d)
    st[:, 1] = rng.uniform(0, 50, n)
    v = rng.uniform(0.5, 30.0, n)
    pd = np.where(rng.random(n) < 0.5, np.nan, rng.uniform(1e-3, 1e-2, n))
    broke, st2, P = cm.impact(rng, d, st, v, pd)
    assert 0 < broke.sum() < n
    for i in range(n):
        K1, F50 = odba._k_consts(code, cpar, d[i])
        b, a0, a1, p = odba._k_impact(code, cpar, d[i], st[i, 0], st[i, 1], v[i], np.log(v[i]), pd[i], K1, F50)
        assert b == broke[i]
        assert a0 == pytest.approx(st2[i, 0], rel=1e-12) and a1 == pytest.approx(st2[i, 1], rel=1e-12, abs=1e-300)
        if b:  # P matters (and is computed) only for the event that breaks
            assert p == pytest.approx(P[i], rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("engine", ENGINES)
def test_breakage_rate_matches_competing_strength_integral(engine):
    """No fatigue, wall impacts only, Poisson(mu) impacts with lognormal F_eq: a feed particle
    survives iff its strength beats every impact, P_surv = int f_b(F) exp(-mu (1 - G(F))) dF."""
    from scipy import integrate

    from predictor.comminution import KalmanModel

    tab = mf_table()
    tab["correlations"]["straight"].pop("particle")
    mf = parse_machine_functions(tab, "mf.json")
    lay = parse_layout(layout_table(straights=(20.0,), edges=(0.005, 0.0050001), w=(1.0,)), "s.toml")
    flow = StubFlow(lay, u_p=10.0)  # 2 s in the pipe, wall rate 3/s: mu = 6 impacts
    mat = material(F50=250.0, fatigue=0.0)
    n = 20000
    r = odba.run_odba(lay, flow, mf, mat, n_particles=n, seed=21, stations_m=[], engine=engine)
    d = 0.00500005
    km = KalmanModel(mat)
    F_med = 0.3 * float(km.hertz_force_N(np.array([d]), np.array([3.0]))[0])  # c F_max at the median v
    F50 = 250.0 * (d / 0.01) ** 2
    G = stats.lognorm(s=1.2 * 0.5, scale=F_med).cdf
    f_b = lambda F: 2.5 / F * (F / F50) ** 2.5 / (1 + (F / F50) ** 2.5) ** 2  # noqa: E731  log-logistic pdf
    p_surv = integrate.quad(lambda x: f_b(np.exp(x)) * np.exp(x) * np.exp(-6.0 * (1 - G(np.exp(x)))),
                            np.log(F50) - 15, np.log(F50) + 15, limit=200)[0]
    expect = 1.0 - p_surv
    assert 0.1 < expect < 0.9
    assert r.breakage_rate == pytest.approx(expect, abs=4 * np.sqrt(expect * (1 - expect) / n))


@pytest.mark.skipif(not odba.HAVE_NUMBA, reason="numba not installed")
def test_engines_agree_statistically(line, mf):
    mat = material(F50=300.0)
    flow = StubFlow(line)
    out = {}
    for eng in ("numpy", "numba"):
        rs = [odba.run_odba(line, flow, mf, mat, n_particles=2000, seed=s, engine=eng) for s in range(6)]
        out[eng] = {k: np.array([getattr(r, k) for r in rs]) for k in ("breakage_rate", "sieve_loss")}
        out[eng]["psd"] = np.array([r.outlet_mass_fractions for r in rs])
        out[eng]["cw"] = np.array([r.collisions_wall_mean[-1] for r in rs])
    for k in ("breakage_rate", "sieve_loss", "psd", "cw"):
        a, b = out["numpy"][k], out["numba"][k]
        se = np.sqrt(a.var(axis=0, ddof=1) / len(a) + b.var(axis=0, ddof=1) / len(b)) + 1e-9
        assert np.all(np.abs(a.mean(axis=0) - b.mean(axis=0)) < 4 * se + 1e-3), k


def test_outlet_target_impact_breaks_more_and_conserves_mass(repo):
    """One head-on impact at the outlet (a cyclone body) adds breakage; mass is conserved."""
    import tomllib

    from predictor import flow1d
    from predictor.layout import parse_layout
    from predictor.machine_functions import load_machine_functions
    from predictor.material import load_material
    from predictor.odba import run_odba

    t = tomllib.loads((repo / "examples/demo_elbow.toml").read_text())
    t.pop("material"), t.pop("machine_functions")
    mat = load_material(repo / "data/materials/gangue.toml")
    mf = load_machine_functions(repo / "data/machine_functions/gangue_elbow.json")
    rates = {}
    for ratio in (0.0, 1.0):
        t["outlet"] = {"impact_velocity_ratio": ratio, "target": "cyclone"}
        lay = parse_layout(t, "outlet test")
        flow = flow1d.solve_flow(lay, mat)
        r = run_odba(lay, flow, mf, mat, n_particles=2000, seed=3, engine="numpy")
        assert abs(r.mass_balance_rel_error) < 1e-12
        rates[ratio] = r.breakage_rate
    # the Monte Carlo standard error of each rate is about sqrt(p (1 - p) / 2000) = 0.008, so a
    # difference of 0.03 is more than 2.5 standard errors of the difference
    assert rates[1.0] > rates[0.0] + 0.03


def _weibull_1(law: dict) -> dict:
    """The same collision law with Weibull waiting times of shape 1 (= exponential, same rate)."""
    rate = law["waiting_time"]["params"]["rate_per_s"]["coef"]
    return {**law, "waiting_time": {"family": "weibull", "params": {"scale_s": _law(1.0 / rate), "shape": _law(1.0)}}}


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("wait,speed", [("exponential", None), ("weibull", None), ("exponential", 5.0)])
def test_post_bend_particle_laws_over_their_fitted_length(line, engine, wait, speed):
    """Format-3 post_bend pp laws (rate 8/s, median 4 m/s) hold over the first 1 m after the bend exit
    (their fitted_length_m), the straight's own (1/s, 1.5 m/s) beyond: pp collisions per particle
    8 x 0.1 s in [0, 1] m and 1 x 0.4 s in [1, 5] m at u_p = 10 m/s; mean impact velocities
    median exp(sigma^2 / 2) of each law. Weibull waits of shape 1 take the residual-clock path at the
    switch and must give the same counts. With the CFD-DEM axial speed there (5 m/s against the 1D
    10 m/s) the rate is per second of a residence twice as long: twice the impacts in [0, 1] m."""
    n = 4000
    tab = mf_table(cpp=1.5)
    tab["format_version"] = 3
    tab["correlations"]["post_bend"] = {"particle": {**_collision(4.0, 0.6, 8.0), "fitted_length_m": [1.0, 1.0]}}
    if speed is not None:
        tab["correlations"]["post_bend"]["particle"]["axial_speed_mps"] = _law(speed)
    if wait == "weibull":
        for sk in ("straight", "post_bend"):
            tab["correlations"][sk]["particle"] = _weibull_1(tab["correlations"][sk]["particle"])
    mf3 = parse_machine_functions(tab, "mf.json")
    assert mf3.post_bend_particle_length_m() == 1.0
    s_exit = line.centreline().s_edges_m[2]
    x = np.array([0.0, 0.5, 1.0, 3.0, 5.0])   # distances from the bend exit (straight of 5 m)
    r = odba.run_odba(line, StubFlow(line), mf3, material(), n_particles=n, seed=8, breakage=False,
                      engine=engine, stations_m=s_exit + x)
    j = [int(np.flatnonzero(np.isclose(r.stations_m, s))[0]) for s in s_exit + x]
    got = np.diff(r.collisions_particle_mean[j])
    f = 1.0 if speed is None else 10.0 / speed
    expect = np.array([8.0 * 0.05 * f, 8.0 * 0.05 * f, 1.0 * 0.2, 1.0 * 0.2])
    np.testing.assert_allclose(got, expect, atol=4 * np.sqrt(expect.max() / n))
    v = r.mean_impact_velocity_particle_mps[j[1:]]
    np.testing.assert_allclose(v[:2], 4.0 * np.exp(0.18), rtol=0.05)
    np.testing.assert_allclose(v[2:], 1.5 * np.exp(0.18), rtol=0.08)
    # upstream of the bend: the straight's own pp rate only
    j_in = int(np.flatnonzero(np.isclose(r.stations_m, line.centreline().s_edges_m[1]))[0])
    assert r.collisions_particle_mean[j_in] == pytest.approx(1.0 * 1.0, abs=4 * np.sqrt(1.0 / n))


@pytest.mark.parametrize("engine", ENGINES)
def test_post_bend_wall_impacts_decay_from_the_bend_exit(line, engine):
    """Format-2 post-bend law: a straight of length L after a bend holds N_inf (1 - exp(-L/lam))
    extra wall impacts on top of rate x residence, with N_inf (exp(-a/lam) - exp(-b/lam)) of
    them between distances a and b from the bend exit."""
    n_inf, lam, n = 6.0, 0.8, 4000
    tab = mf_table(cpp=1.5)
    tab["format_version"] = 2
    tab["correlations"]["straight"]["post_bend"] = {"impacts_per_passage": _law(n_inf), "decay_length_m": _law(lam)}
    mf_pb = parse_machine_functions(tab, "mf.json")
    assert mf_pb.post_bend(np.array([0.005]), 20.0, 90.0)[0][0] == n_inf
    cl = line.centreline()
    s_exit = cl.s_edges_m[2]
    x = np.array([0.0, 0.4, 1.0, 2.0, 5.0])   # distances from the bend exit, m (straight of 5 m)
    r = odba.run_odba(line, StubFlow(line), mf_pb, material(), n_particles=n, seed=6, breakage=False,
                      engine=engine, stations_m=s_exit + x)
    j = [int(np.flatnonzero(np.isclose(r.stations_m, s))[0]) for s in s_exit + x]
    got = np.diff(r.collisions_wall_mean[j])
    rate = 3.0 * np.diff(x) / 10.0           # straight wall rate 3/s at u_p = 10 m/s
    expect = n_inf * (np.exp(-x[:-1] / lam) - np.exp(-x[1:] / lam)) + rate
    np.testing.assert_allclose(got, expect, atol=4 * np.sqrt(expect.max() / n))
    # the straight before the bend has no post-bend impacts: rate x residence only
    j_in = int(np.flatnonzero(np.isclose(r.stations_m, cl.s_edges_m[1]))[0])
    assert r.collisions_wall_mean[j_in] == pytest.approx(3.0 * 1.0, abs=4 * np.sqrt(3.0 / n))
    # with breakage the fragments born in the straight draw their remaining share: mass still closes
    rb = odba.run_odba(line, StubFlow(line), mf_pb, material(F50=50.0), n_particles=1000, seed=6, engine=engine)
    assert abs(rb.mass_balance_rel_error) < 1e-12


@pytest.mark.parametrize("engine", ENGINES)
def test_post_bend_excess_impacts_take_their_own_velocity_law(line, engine):
    """Format 6: the post-bend excess impacts draw their normal velocity from
    correlations.straight.post_bend.impact_velocity (lognormal, mean 9 e^0.045 m/s), the straight's
    rate-clock impacts from its own law (mean 3 e^0.125 m/s): between distances a and b from the
    bend exit the mean is the mixture's, weighted by N_inf (exp(-a/lam) - exp(-b/lam)) excess and
    rate x residence own impacts. Without the law (format 2) every impact there has the straight's."""
    n_inf, lam, n = 6.0, 0.8, 4000
    tab = mf_table(cpp=1.5)
    tab["format_version"] = 6
    tab["correlations"]["straight"]["post_bend"] = {
        "impacts_per_passage": _law(n_inf), "decay_length_m": _law(lam),
        "impact_velocity": {"family": "lognormal", "params": {"median_mps": _law(9.0), "sigma_ln": _law(0.3)}}}
    mf6 = parse_machine_functions(tab, "mf.json")
    s_exit = line.centreline().s_edges_m[2]
    x = np.array([0.0, 0.4, 1.0, 2.0, 5.0])
    v_ex, v_own = 9.0 * np.exp(0.045), 3.0 * np.exp(0.125)
    n_ex = n_inf * (np.exp(-x[:-1] / lam) - np.exp(-x[1:] / lam))
    n_own = 3.0 * np.diff(x) / 10.0
    for mf_, expect in ((mf6, (n_ex * v_ex + n_own * v_own) / (n_ex + n_own)),
                        (parse_machine_functions({**tab, "format_version": 2, "correlations": {
                            **tab["correlations"], "straight": {**tab["correlations"]["straight"], "post_bend": {
                                "impacts_per_passage": _law(n_inf), "decay_length_m": _law(lam)}}}}, "mf2.json"),
                         np.full(x.size - 1, v_own))):
        r = odba.run_odba(line, StubFlow(line), mf_, material(), n_particles=n, seed=8, breakage=False,
                          engine=engine, stations_m=s_exit + x)
        j = [int(np.flatnonzero(np.isclose(r.stations_m, s))[0]) for s in s_exit + x]
        got = r.mean_impact_velocity_wall_mps[j[1:]]
        np.testing.assert_allclose(got, expect, rtol=0.03)


def _entry_mf(wait="exponential", entry_m=2.0):
    """Format 5: entry laws (wall 12/s at median 1 m/s, pp 4/s) over the first ``entry_m`` of a line,
    the developed straight laws (wall 3/s at 3 m/s, pp 1/s) beyond."""
    tab = mf_table(cpp=1.5)
    tab["format_version"] = 5
    tab["correlations"]["entry"] = {"wall": {**_collision(1.0, 0.5, 12.0), "fitted_length_m": [1.0, 1.2]},
                                    "particle": _collision(1.5, 0.6, 4.0)}
    tab["correlations"]["straight"]["developed_from_m"] = entry_m
    if wait == "weibull":
        for sk in ("straight", "entry"):
            for ck in ("wall", "particle"):
                tab["correlations"][sk][ck] = _weibull_1(tab["correlations"][sk][ck])
    return parse_machine_functions(tab, "mf.json")


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("wait", ["exponential", "weibull"])
def test_entry_laws_over_the_entry_length_then_the_developed_ones(engine, wait):
    """Format 5: the straights before the first bend use the entry laws up to 2 m from the inlet (across a
    junction of two straights at 1 m), the developed straight laws beyond; at u_p = 10 m/s wall collisions
    per particle 12 x 0.1 per metre there and 3 x 0.1 beyond, pp 4 x 0.1 and 1 x 0.1, and the mean wall
    impact velocity of each law. Weibull waits of shape 1 take the residual-clock path at the switch
    and must give the same counts. The straight after the bend is not an entry straight."""
    mf5 = _entry_mf(wait)
    assert mf5.entry_length_m() == 2.0
    tab = layout_table(straights=(3.0, 4.0))
    tab["segments"].insert(0, {"kind": "straight", "length_m": 1.0, "inclination_deg": 0.0})
    lay = parse_layout(tab, "line.toml")
    cl = lay.centreline()
    s_exit = cl.s_edges_m[3]
    st = np.array([0.0, 1.0, 2.0, 4.0, s_exit, s_exit + 2.0])
    n = 4000
    r = odba.run_odba(lay, StubFlow(lay), mf5, material(), n_particles=n, seed=9, breakage=False, engine=engine,
                      stations_m=st)
    j = [int(np.flatnonzero(np.isclose(r.stations_m, s))[0]) for s in st]
    w, p = r.collisions_wall_mean[j], r.collisions_particle_mean[j]
    exp_w = np.array([1.2, 1.2, 0.6, 3.0 * 0.2])
    exp_p = np.array([0.4, 0.4, 0.2, 1.0 * 0.2])
    np.testing.assert_allclose(np.diff(w)[[0, 1, 2, 4]], exp_w, atol=4 * np.sqrt(1.2 / n))
    np.testing.assert_allclose(np.diff(p)[[0, 1, 2, 4]], exp_p, atol=4 * np.sqrt(0.4 / n))
    v = r.mean_impact_velocity_wall_mps[j]
    np.testing.assert_allclose(v[1:3], 1.0 * np.exp(0.125), rtol=0.04)
    np.testing.assert_allclose(v[[3, 5]], 3.0 * np.exp(0.125), rtol=0.04)


@pytest.mark.parametrize("engine", ENGINES)
def test_no_entry_laws_after_a_bend_inside_the_entry_length(engine):
    """A bend 1 m after the inlet ends the entry zone early: the straight after it is a developed one."""
    mf5 = _entry_mf(entry_m=2.0)
    lay = parse_layout(layout_table(straights=(1.0, 4.0)), "line.toml")
    cl = lay.centreline()
    st = np.array([0.0, 1.0, cl.s_edges_m[2], cl.s_edges_m[2] + 1.0])
    n = 4000
    r = odba.run_odba(lay, StubFlow(lay), mf5, material(), n_particles=n, seed=10, breakage=False, engine=engine,
                      stations_m=st)
    j = [int(np.flatnonzero(np.isclose(r.stations_m, s))[0]) for s in st]
    w = np.diff(r.collisions_wall_mean[j])
    assert w[0] == pytest.approx(1.2, abs=4 * np.sqrt(1.2 / n))
    assert w[2] == pytest.approx(0.3, abs=4 * np.sqrt(1.2 / n))
