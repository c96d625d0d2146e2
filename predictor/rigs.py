"""Published test rigs described as layouts, so that a row of measurements becomes a layout.

Gangue elbow rig (Zhang, Chen & Ji, Processes 13 (2025) 1408; ../shared/reference/gangue_elbow_rig.md):
- 50 mm horizontal pipe, 3.0 m (60 D) from the flow meter to the cyclone, one elbow.
  The elbow position is not published: we place it halfway (1.5 m + elbow + 1.5 m).
- Bend radius is not published: we take R/D = 1, short-radius elbows (reasons in the rig's
  README: with R/D 1.5 the predicted elbow-angle effect is too weak).
- "Air pressure" Pa (0.4-1.0 MPa) is read as the supply pressure; the gauge pressure of the
  line at the feed point is a fixed fraction beta of it (``line_gauge_fraction_of_pa``), so the
  absolute inlet pressure is beta Pa + 101325 Pa. beta = 0 is a line open to the atmosphere
  at the cyclone, beta = 1 a line at the full supply pressure. Reason: at a fixed air velocity
  only a line pressure acts on the flow (through the gas density, hence drag and the gas-phase
  losses), and the paper finds Pa the strongest factor for the pressure drop; where between
  tank and line the pressure falls is not published, so beta is calibrated on the measured
  pressure drops (with the feed velocity ratio; the solids friction stays the published one).
- 1 kg/s of gangue, one narrow size class per scheme (d_lo-d_hi mm).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

from .layout import Layout, parse_layout
from .validation import InputError

P_ATM_PA = 101325.0
GANGUE_COLUMNS = ("scheme", "alpha_deg", "d_lo_mm", "d_hi_mm", "va_mps", "pa_mpa", "pbr_pct", "dp_kpa")
RIG_DIR = Path(__file__).resolve().parents[1] / "data" / "validation"


@dataclass(frozen=True)
class ElbowRig:
    """Geometry and feed of a one-elbow rig (data/validation/<rig>/rig.toml)."""

    diameter_m: float = 0.05
    roughness_m: float = 1.0e-6
    straight_before_m: float = 1.5
    straight_after_m: float = 1.5
    bend_radius_over_D: float = 1.5
    solids_mass_flow_kgps: float = 1.0
    feed_velocity_ratio: float = 0.1
    line_gauge_fraction_of_pa: float = 1.0  # beta: line gauge pressure at the feed / air pressure Pa
    outlet_impact_velocity_ratio: float = 0.0


def load_rig(path: str | Path) -> ElbowRig:
    from .validation import Fields, check_format_version, read_toml

    path = Path(path)
    f = Fields(read_toml(path), str(path))
    check_format_version(f)
    rig = ElbowRig(
        diameter_m=f.number("diameter_m", lo=1e-3, hi=2.0, unit="m"),
        roughness_m=f.number("roughness_m", lo=0.0, hi=1e-3, default=1e-6, unit="m"),
        straight_before_m=f.number("straight_before_m", lo=0.0, hi=1e4, lo_open=True, unit="m"),
        straight_after_m=f.number("straight_after_m", lo=0.0, hi=1e4, lo_open=True, unit="m"),
        bend_radius_over_D=f.number("bend_radius_over_D", lo=1.0, hi=1000.0),
        solids_mass_flow_kgps=f.number("solids_mass_flow_kgps", lo=0.0, hi=1e3, unit="kg/s"),
        feed_velocity_ratio=f.number("feed_velocity_ratio", lo=0.0, hi=1.0, lo_open=True, default=0.1),
        line_gauge_fraction_of_pa=_line_gauge_fraction(f),
        outlet_impact_velocity_ratio=f.number("outlet_impact_velocity_ratio", lo=0.0, hi=1.5, default=0.0),
    )
    f.reject_unknown()
    return rig


def _line_gauge_fraction(f) -> float:
    """beta from ``line_gauge_fraction_of_pa`` (0-1), or from the older boolean
    ``line_pressure_is_gauge_at_feed`` (true = 1, false = 0); not both."""
    if f.has("line_pressure_is_gauge_at_feed"):
        if f.has("line_gauge_fraction_of_pa"):
            raise f.error("line_pressure_is_gauge_at_feed", True, "give either this or line_gauge_fraction_of_pa, not both")
        v = f.raw("line_pressure_is_gauge_at_feed")
        if not isinstance(v, bool):
            raise f.error("line_pressure_is_gauge_at_feed", v, "true or false")
        return 1.0 if v else 0.0
    return f.number("line_gauge_fraction_of_pa", lo=0.0, hi=1.0, default=1.0)


def rig_toml(rig: str = "gangue_elbow") -> Path:
    """The rig file the validation and calibration runs read (for their provenance hashes)."""
    return RIG_DIR / rig / "rig.toml"


def gangue_rig() -> ElbowRig:
    return load_rig(rig_toml("gangue_elbow"))


@dataclass(frozen=True)
class Scheme:
    scheme: str
    alpha_deg: float
    d_lo_mm: float
    d_hi_mm: float
    va_mps: float
    pa_mpa: float
    pbr_pct: float | None
    dp_kpa: float | None


def gangue_elbow_layout(alpha_deg: float, d_lo_mm: float, d_hi_mm: float, va_mps: float, pa_mpa: float,
                        name: str | None = None, rig: ElbowRig | None = None) -> Layout:
    """Layout of the gangue elbow rig for one scheme (see module docstring for the assumptions)."""
    rig = rig or gangue_rig()
    p_abs = rig.line_gauge_fraction_of_pa * pa_mpa * 1e6 + P_ATM_PA
    table = {
        "format_version": 1,
        "name": name or f"gangue elbow alpha={alpha_deg:g} deg d={d_lo_mm:g}-{d_hi_mm:g} mm va={va_mps:g} m/s Pa={pa_mpa:g} MPa",
        "pipe": {"diameter_m": rig.diameter_m, "roughness_m": rig.roughness_m},
        "gas": {"superficial_velocity_mps": va_mps, "pressure_Pa": p_abs, "pressure_at": "inlet", "temperature_K": 293.15},
        "solids": {"mass_flow_kgps": rig.solids_mass_flow_kgps, "feed_velocity_ratio": rig.feed_velocity_ratio,
                   "psd": {"edges_m": [d_lo_mm * 1e-3, d_hi_mm * 1e-3], "mass_fractions": [1.0]}},
        "segments": [
            {"kind": "straight", "length_m": rig.straight_before_m, "inclination_deg": 0.0},
            {"kind": "bend", "elbow_angle_deg": alpha_deg, "radius_over_D": rig.bend_radius_over_D, "plane": "horizontal"},
            {"kind": "straight", "length_m": rig.straight_after_m},
        ],
        "outlet": {"impact_velocity_ratio": rig.outlet_impact_velocity_ratio, "target": "cyclone"},
    }
    return parse_layout(table, source=table["name"])


def read_schemes(path: str | Path) -> list[Scheme]:
    """Read a CSV with the columns of gangue_elbow_calibration.csv; measured columns may be empty."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            n_columns = len(reader.fieldnames or [])
    except FileNotFoundError:
        raise InputError(str(path), "<file>", str(path), "file does not exist") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(str(path), "<file>", str(path), f"cannot be read as a UTF-8 CSV ({exc.__class__.__name__})") from None
    if not rows:
        raise InputError(str(path), "<rows>", 0, "needs at least one scheme row")
    missing = [c for c in GANGUE_COLUMNS if c not in rows[0]]
    if missing:
        raise InputError(str(path), missing[0], None, "missing column; needs " + ", ".join(GANGUE_COLUMNS))
    limits = {"alpha_deg": (0.0, 179.0), "d_lo_mm": (0.01, 24.0), "d_hi_mm": (0.01, 24.0),
              "va_mps": (1.0, 100.0), "pa_mpa": (0.0, 5.0), "pbr_pct": (0.0, 100.0), "dp_kpa": (0.0, 1000.0)}
    out, seen = [], {}
    for i, row in enumerate(rows):
        if None in row:                       # csv.DictReader puts values beyond the header under None
            raise InputError(str(path), f"row {i + 2}", ",".join(row[None]),
                             f"has more values than the header's {n_columns} columns")
        name = str(row.get("scheme") or "").strip()
        if not name:
            raise InputError(str(path), f"row {i + 2}.scheme", name, "must name the scheme (not empty)")
        if name in seen:
            raise InputError(str(path), f"row {i + 2}.scheme", name, f"must be unique (also in row {seen[name]})")
        seen[name] = i + 2
        vals = {}
        for col, (lo, hi) in limits.items():
            raw = (row.get(col) or "").strip()
            if raw == "" and col in ("pbr_pct", "dp_kpa"):
                vals[col] = None
                continue
            try:
                v = float(raw)
            except ValueError:
                raise InputError(str(path), f"row {i + 2}.{col}", raw, "must be a number") from None
            if not (lo <= v <= hi) or math.isnan(v):
                raise InputError(str(path), f"row {i + 2}.{col}", v, f"allowed range [{lo:g}, {hi:g}]")
            vals[col] = v
        if vals["d_hi_mm"] <= vals["d_lo_mm"]:
            raise InputError(str(path), f"row {i + 2}.d_hi_mm", vals["d_hi_mm"], "must exceed d_lo_mm")
        if vals["dp_kpa"] is not None and vals["dp_kpa"] >= 1000.0 * vals["pa_mpa"]:
            raise InputError(str(path), f"row {i + 2}.dp_kpa", vals["dp_kpa"],
                             f"must be below the air pressure pa_mpa = {vals['pa_mpa']:g} MPa (= {1000 * vals['pa_mpa']:g} kPa): "
                             "the line cannot lose more pressure than its supply gives")
        out.append(Scheme(name, **vals))
    return out


RIGS = {"gangue_elbow": gangue_elbow_layout}


def scheme_layout(rig: str, s: Scheme, rig_params: ElbowRig | None = None) -> Layout:
    if rig not in RIGS:
        raise InputError("<command line>", "rig", rig, "known rigs: " + ", ".join(RIGS))
    return RIGS[rig](s.alpha_deg, s.d_lo_mm, s.d_hi_mm, s.va_mps, s.pa_mpa, name=f"scheme {s.scheme}", rig=rig_params)
