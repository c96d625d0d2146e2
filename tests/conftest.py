"""Shared fixtures. Golden files are regenerated only with --regen-golden (Cantera's way)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="rewrite golden files in tests/**/golden/ from the current code")


@pytest.fixture
def regen_golden(request) -> bool:
    return request.config.getoption("--regen-golden")


@pytest.fixture
def repo() -> Path:
    return REPO
