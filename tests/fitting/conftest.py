"""Shared synthetic logs: three 'cases' at different gas velocities drawn from known machine
functions (fitting.synthetic.default_truth), fitted once per session."""
from __future__ import annotations

import pytest

from fitting.machine_functions import FitOptions, fit_logs
from fitting.synthetic import SyntheticCase, write_case

U_GAS = (15.0, 22.0, 30.0)


@pytest.fixture(scope="session")
def synthetic_logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    return [write_case(root / f"u{u:g}", SyntheticCase(name=f"u{u:g}", u_gas_mps=u, particles_per_class=1500),
                       seed=i + 1) for i, u in enumerate(U_GAS)]


@pytest.fixture(scope="session")
def fitted(synthetic_logs):
    return fit_logs(synthetic_logs, options=FitOptions(n_boot=200, seed=3, deterministic=True),
                    warn=lambda msg: None)

