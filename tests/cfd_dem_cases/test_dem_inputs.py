"""Inputs the particle stage prepares for LIGGGHTS (no solver): gas field checks, pressure
gradients, the binary field for fix gas/drag, PSD templates and the drag update interval."""
from __future__ import annotations

import numpy as np
import pytest

from cfd_dem_cases import dem
from predictor.validation import InputError


def test_pressure_gradient_exact_for_linear_field():
    rng = np.random.default_rng(1)
    c = rng.random((500, 3))
    g = dem.pressure_gradient(c, 3.0 * c[:, 0] - 2.0 * c[:, 2] + 0.5)
    np.testing.assert_allclose(g, np.tile([3.0, 0.0, -2.0], (500, 1)), atol=1e-8)


def test_gas_field_version_and_binary_layout(tmp_path):
    f = dem.write_uniform_gas_field(tmp_path / "g.npz", (0, 0, 0), (1, 1, 1), (5.0, 0.0, 0.0), 1.2, 1.8e-5,
                                    k_m2ps2=0.1, epsilon_m2ps3=2.0, n=3)
    gas = dem.load_gas_npz(f)
    dem.write_gas_binary(gas, tmp_path / "g.bin", with_gradient=False)
    raw = np.fromfile(tmp_path / "g.bin", dtype="<f8")
    n = int(np.frombuffer(raw[:1].tobytes(), "<i8")[0])
    assert n == 27 and len(raw) == 1 + 12 * n
    np.testing.assert_allclose(raw[1 + 11 * n:], -1.0)   # no coupling slices
    np.testing.assert_allclose(raw[1:1 + 3 * n].reshape(n, 3), gas["cell_centres_m"])
    np.testing.assert_allclose(raw[1 + 3 * n:1 + 6 * n].reshape(n, 3)[:, 0], 5.0)
    np.testing.assert_allclose(raw[1 + 6 * n:1 + 7 * n], 0.1)
    np.testing.assert_allclose(raw[1 + 7 * n:1 + 8 * n], 2.0)
    data = dict(np.load(f))
    data["format_version"] = np.array(2)
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(InputError, match="format_version"):
        dem.load_gas_npz(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="does not exist"):
        dem.load_gas_npz(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("junk")                  # a corrupt file: a message, not a traceback
    with pytest.raises(InputError, match="not a readable gas field NPZ"):
        dem.load_gas_npz(tmp_path / "junk.npz")


def test_psd_templates_keep_class_mass_fractions():
    t = dem.psd_templates([0.002, 0.0025, 0.003], [0.3, 0.7], 3)
    assert len(t) == 6
    assert sum(w for _, w in t) == pytest.approx(1.0)
    assert sum(w for d, w in t if d < 0.0025) == pytest.approx(0.3)
    assert all(0.002 < d < 0.003 for d, _ in t)


def test_drag_update_interval_bounded_by_relaxation_and_cell_crossing():
    n = dem.drag_update_interval(0.01, 2300.0, 1.2, 1.8e-5, 0.85, 25.0, 0.01, 25.0, 1e-6)
    assert n == 40                     # 0.1 cell / u = 40 us, far below 1 % of tau (~0.05 s)
    from predictor.drag import relaxation_time_s

    tau = float(relaxation_time_s(1e-4, 1.0, 2300.0, 1.2, 1.8e-5, 1.0))     # 0.1 mm: ~43 ms
    assert dem.drag_update_interval(1e-4, 2300.0, 1.2, 1.8e-5, 1.0, 1.0, 0.01, 1.0, 1e-5) == int(0.01 * tau / 1e-5)
    assert dem.drag_update_interval(0.01, 2300.0, 1.2, 1.8e-5, 0.85, 25.0, 1.0, 25.0, 1e-6) == 50  # cap


def test_settings_from_case_extra_options(tmp_path):
    from types import SimpleNamespace

    d = SimpleNamespace(timestep_s=None, duration_s=0.5, log_start_s=0.1, seed=3, max_particles=None,
                        extra={"softening": 10, "drag_every": 5})
    s = dem.DemSettings.from_case(SimpleNamespace(dem=d, feed_fraction=0.2, path="c.toml"))
    assert (s.softening, s.drag_every, s.feed_fraction, s.seed) == (10.0, 5, 0.2, 3)
    d.extra = {"sofening": 10}
    with pytest.raises(InputError, match="dem.extra.sofening"):
        dem.DemSettings.from_case(SimpleNamespace(dem=d, feed_fraction=0.2, path="c.toml"))
    d.extra = {"softening": 0.5}
    with pytest.raises(InputError, match="dem.softening"):
        dem.DemSettings.from_case(SimpleNamespace(dem=d, feed_fraction=0.2, path="c.toml"))
