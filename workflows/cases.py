"""Case files of a rig sweep: one layout + one CFD-DEM case TOML per (gas velocity, deflection).

Used by workflows/Snakefile; the sweep definition is workflows/config/<rig>.yaml.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import tomli_w
import yaml

REPO = Path(__file__).resolve().parents[1]


def case_names(cfg: dict) -> list[str]:
    return [f"u{u:g}_defl{t:g}" for u in cfg["velocities_mps"] for t in cfg["deflections_deg"]]


def case_tables(cfg: dict, name: str, case_dir: Path) -> tuple[dict, dict]:
    """Layout and case tables of one sweep case (docs/formats.md sections 1 and 4)."""
    u = float(name.split("_")[0][1:])
    theta = float(name.split("defl")[1])
    layout = {
        "format_version": 1,
        "name": f"{cfg['rig']} CFD-DEM section, u = {u:g} m/s, deflection {theta:g} deg",
        "material": str((REPO / cfg["material"]).resolve()),
        "pipe": {"diameter_m": cfg["diameter_m"], "roughness_m": 1.0e-6},
        "gas": {"superficial_velocity_mps": u, "pressure_Pa": cfg["pressure_Pa"], "pressure_at": "outlet",
                "temperature_K": 293.15},
        "solids": {"mass_flow_kgps": cfg["solids_mass_flow_kgps"],
                   "psd": {"edges_m": cfg["edges_m"], "mass_fractions": cfg["mass_fractions"]}},
        "segments": [
            {"kind": "straight", "length_m": cfg["straight_before_m"], "inclination_deg": 0.0},
            {"kind": "bend", "deflection_deg": theta, "radius_over_D": cfg["bend_radius_over_D"], "plane": "horizontal"},
            {"kind": "straight", "length_m": cfg["straight_after_m"]},
        ],
    }
    case = {
        "format_version": 1, "name": name, "layout": "layout.toml",
        "material": str((REPO / cfg["material"]).resolve()),
        "feed_fraction": cfg["feed_fraction"], "mesh": dict(cfg.get("mesh", {})), "dem": dict(cfg.get("dem", {})),
    }
    if "gas" in cfg:
        case["gas"] = dict(cfg["gas"])
    return layout, case


def write_case(cfg: dict, name: str, case_dir: Path) -> Path:
    case_dir.mkdir(parents=True, exist_ok=True)
    layout, case = case_tables(cfg, name, case_dir)
    (case_dir / "layout.toml").write_text(tomli_w.dumps(layout))
    tmp = case_dir / ".case.toml.tmp"
    tmp.write_text(tomli_w.dumps(case))
    tmp.replace(case_dir / "case.toml")
    return case_dir / "case.toml"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="write the case files of a rig sweep")
    p.add_argument("config", help="workflows/config/<rig>.yaml")
    p.add_argument("case", help="case name (u<velocity>_defl<deflection>)")
    p.add_argument("--out", required=True, help="case folder")
    a = p.parse_args(argv)
    cfg = yaml.safe_load(Path(a.config).read_text())
    write_case(cfg, a.case, Path(a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
