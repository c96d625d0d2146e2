"""Fixtures for the cfd_dem_cases tests of the OpenFOAM part: write a layout + case pair."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))  # for ofcase_helpers
from ofcase_helpers import layout_text  # noqa: E402


@pytest.fixture
def foam_case(tmp_path):
    """foam_case(segments_toml, mesh_toml="", gas_toml="", **layout_kw) -> Case path."""
    counter = {"n": 0}

    def _make(segments: str, mesh: str = "", gas: str = "", **kw) -> Path:
        counter["n"] += 1
        d = tmp_path / f"case{counter['n']}"
        d.mkdir()
        (d / "layout.toml").write_text(layout_text(segments, **kw))
        body = f'format_version = 1\nname = "test{counter["n"]}"\nlayout = "layout.toml"\n'
        body += f"[mesh]\n{mesh}\n[gas]\n{gas}\n"
        (d / "case.toml").write_text(body)
        return d / "case.toml"

    return _make
