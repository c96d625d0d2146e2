"""Power-law correlations: exact recovery, identifiability flags, lack-of-fit widening."""
import numpy as np

from fitting.correlations import evaluate, fit_power_law


def _grid():
    u, d, th = np.meshgrid([15.0, 25.0, 35.0], [1e-3, 2e-3, 4e-3], [45.0, 90.0, 135.0], indexing="ij")
    return u.ravel(), d.ravel(), th.ravel()


def test_exact_power_law_recovered():
    u, d, th = _grid()
    y = 0.3 * u ** 1.2 * (d / 1e-3) ** -0.4 * (th / 90) ** 0.7
    e = fit_power_law(u, d, th, y, np.ones_like(u))
    assert np.allclose([e["coef"], e["exp_u"], e["exp_d"], e["exp_theta"]], [0.3, 1.2, -0.4, 0.7])
    assert e["r2"] > 0.999999 and "fixed" not in e
    assert np.isclose(evaluate(e, 20.0, 3e-3, 60.0), 0.3 * 20 ** 1.2 * 3 ** -0.4 * (60 / 90) ** 0.7)


def test_single_velocity_and_collinear_terms_fixed():
    d = np.array([1e-3, 2e-3, 4e-3])
    e = fit_power_law(np.full(3, 20.0), d, None, 2 * (d / 1e-3) ** 0.5, np.ones(3))
    assert e["exp_u"] == 0.0 and e["fixed"]["exp_u"].startswith("not identifiable")
    assert e["fixed"]["exp_theta"].startswith("straight")
    assert np.isclose(e["exp_d"], 0.5)
    # u and d change together: only the first can be fitted
    u = np.array([10.0, 20.0, 40.0])
    e2 = fit_power_law(u, d, None, u, np.ones(3))
    assert "exp_d" in e2["fixed"] and np.isclose(e2["exp_u"], 1.0)


def test_lack_of_fit_widens_intervals():
    rng = np.random.default_rng(1)
    u, d, th = _grid()
    truth = 0.3 * u
    boot = truth[:, None] * np.exp(0.01 * rng.standard_normal((u.size, 200)))   # 1 % sampling noise
    y_scatter = truth * np.exp(0.1 * rng.standard_normal(u.size))              # 10 % misfit
    tight = fit_power_law(u, d, th, truth, np.ones_like(u), boot)
    wide = fit_power_law(u, d, th, y_scatter, np.ones_like(u), y_scatter[:, None] / truth[:, None] * boot)
    w = lambda e: e["ci95"]["exp_u"][1] - e["ci95"]["exp_u"][0]  # noqa: E731
    assert wide["ci_inflation"] > 5 and w(wide) > 5 * w(tight)
    assert wide["ci95"]["exp_u"][0] < 1.0 < wide["ci95"]["exp_u"][1]


def test_tiny_spread_and_wild_exponents_are_fixed():
    # one size class whose mean diameter wobbles by 0.5 % between cases: no d exponent
    u = np.array([20.0, 25.0, 30.0])
    d = np.array([0.00999, 0.01004, 0.01001])
    y = np.array([1.0, 1.3, 1.1])
    e = fit_power_law(u, d, None, y, np.ones(3))
    assert e["exp_d"] == 0.0 and "less than 5 %" in e["fixed"]["exp_d"]
    # two variables with 6 % spread fitted to noise can give absurd exponents: dropped
    u2 = np.array([20.0, 21.2, 20.0, 21.2])
    d2 = np.array([1e-3, 1e-3, 1.06e-3, 1.06e-3])
    y2 = np.array([1.0, 3.0, 1.0, 3.0])          # exp_u = ln 3 / ln 1.06 = 19: an artefact
    e2 = fit_power_law(u2, d2, None, y2, np.ones(4))
    assert all(abs(e2[t]) <= 10 for t in ("exp_u", "exp_d"))
    assert "beyond" in e2["fixed"]["exp_u"] and e2["exp_u"] == 0.0


def test_deflection_curvature_recovered_with_three_deflections():
    """A dependence on deflection that is not a power law (a quadratic in ln deflection) is
    recovered when the data hold three deflections."""
    u, d, th = _grid()
    lt = np.log(th / 90)
    y = 0.3 * u ** 1.2 * (d / 1e-3) ** -0.4 * np.exp(lt * (0.7 - 0.5 * lt))
    e = fit_power_law(u, d, th, y, np.ones_like(u))
    assert np.allclose([e["coef"], e["exp_u"], e["exp_d"], e["exp_theta"], e["exp_theta2"]], [0.3, 1.2, -0.4, 0.7, -0.5])
    l60 = np.log(60 / 90)
    assert np.isclose(evaluate(e, 20.0, 3e-3, 60.0), 0.3 * 20 ** 1.2 * 3 ** -0.4 * np.exp(l60 * (0.7 - 0.5 * l60)))


def test_two_deflections_keep_a_plain_power_law():
    """Two deflections cannot identify a curvature: the law stays a power law in deflection and
    does not mention exp_theta2 (files fitted on two deflections are unchanged)."""
    u, d, th = _grid()
    keep = th != 135.0
    y = 0.3 * u ** 1.2 * (th / 90) ** 0.7
    e = fit_power_law(u[keep], d[keep], th[keep], y[keep], np.ones(keep.sum()))
    assert "exp_theta2" not in e and "exp_theta2" not in e.get("fixed", {})
    assert np.isclose(e["exp_theta"], 0.7)
