"""Layout/case text helpers for the OpenFOAM-part tests (imported by test_*.py)."""
from __future__ import annotations


def layout_text(segments: str, d_m: float = 0.05, u_mps: float = 20.0, edges: str = "[0.002, 0.003]") -> str:
    return f"""format_version = 1
name = "test line"
[pipe]
diameter_m = {d_m}
roughness_m = 1.0e-6
[gas]
superficial_velocity_mps = {u_mps}
pressure_Pa = 101325.0
pressure_at = "outlet"
temperature_K = 293.15
[solids]
mass_flow_kgps = 0.01
[solids.psd]
edges_m = {edges}
mass_fractions = [1.0]
{segments}
"""


def straight(length_m: float, incl: float | None = None) -> str:
    s = f'\n[[segments]]\nkind = "straight"\nlength_m = {length_m}\n'
    return s + (f"inclination_deg = {incl}\n" if incl is not None else "")


def bend(deflection_deg: float, r_over_d: float, plane: str = "horizontal", extra: str = "") -> str:
    return (f'\n[[segments]]\nkind = "bend"\ndeflection_deg = {deflection_deg}\nradius_over_D = {r_over_d}\n'
            f'plane = "{plane}"\n{extra}')
