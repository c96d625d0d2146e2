"""Steady one-dimensional dilute gas-solid flow along the layout centreline.

The flow field the ODBA runs in (Uzi, Kalman & Levy, section 2.1; model_reference.md section 3).
Unknowns along the arc length s: the pressure P and one particle velocity u_i per size class.
Assumptions (paper's list plus ours, [S] = our choice):

1. Steady, isothermal ideal gas, rho_g = P / (R_s T).
2. Gas continuity rho_g eps v A = m_g (v interstitial, u_g = eps v superficial); solids
   continuity rho_p alpha_i u_i A = m_i; eps = 1 - sum alpha_i.
3. Gas momentum  G v dv/ds = -eps dP/ds - sum F_D,i - F_wg - eps rho_g g sin(theta)  (G = m_g/A).
   Solids momentum  rho_p alpha_i u_i du_i/ds = -alpha_i dP/ds + F_D,i - F_wp,i - alpha_i rho_p g sin(theta).
   theta = inclination of the centreline tangent (z up). The two are solved together for
   dP/ds and du_i/ds (the gas-acceleration term includes compressibility and voidage change).
4. Drag F_D,i = 3/4 C_D rho_g alpha_i |v - u_i| (v - u_i) / d_i * eps^-n, C_D Haider-Levenspiel with
   the material sphericity (:mod:`predictor.drag`), Re_p = rho_g |v - u_i| d_i / mu (no eps in
   Re), n = ``voidage_exponent`` (default 2.65, Wen-Yu / Di Felice style; 0 switches it off).
5. Gas wall friction F_wg = f_D rho_g v^2 / (2 D), Darcy f_D = 4 f_Fanning from
   ``fluids.friction.friction_factor(Method="Colebrook")`` at Re = m_g D / (A mu), which is
   constant along an isothermal line (mass flux and viscosity are).
6. Solids wall friction F_wp,i = k 2 f_s,i rho_p alpha_i u_i^2 / D (Fanning form, [R]),
   f_s = cos^2(theta) f_KS + sin^2(theta) f_Yang  ([S] blend), with
   Konno & Saito (1969) f_KS = 0.0285 sqrt(g D) / u_i (horizontal) and
   Yang (1978) f_Yang = 0.00315 (1-eps)/eps^3 [(1-eps) u_t / |v - u_i|]^-0.979 (vertical),
   u_t from the explicit Kunii-Levenspiel form. k = ``solids_friction_factor`` (default 1, the
   published value; ``predictor calibrate`` can fit it). Both correlations are unconfirmed [R]
   (model_reference.md 3.1).
7. Feed: the particles enter at u_i = max(``inlet_particle_velocity_ratio`` * v, the velocity
   that keeps the inlet solids fraction <= ``max_inlet_solids_fraction``) and accelerate.
8. Bends (paper's assumption 7): the gas loses dP = 1/2 rho_g u_g^2 K (u_g superficial at the
   bend entry), K = ``fluids.fittings.bend_rounded(D, angle, rc=R, Re, roughness,
   method=bend_loss_method)`` for the actual angle and R/D, spread uniformly over the arc
   length, plus the gas hydrostatic head; the K of the Rennels method includes the wall
   friction along the arc, so no separate gas friction is added there. The paper uses
   K = 0.25 at R/D = 1, 90 deg; Rennels gives 0.32 there (D = 50 mm, Re = 8e4), 0.23 at R/D = 1.5.
   Particles (paper's assumption 6): u_out = eta u_in with eta = bend_velocity_ratio(d_m,
   u_gas_mps, deflection_deg) (the CFD-DEM machine function) or, by default, the sliding law
   eta = exp(-mu_w theta) with mu_w = material.dem.friction_pw; inside the bend u_i falls
   geometrically, u_i(phi) = u_in eta^(phi/theta) (exact for the sliding law). Downstream the
   particles re-accelerate through the momentum equations (acceleration zone).
9. Pressure: marched from the inlet if ``layout.gas.pressure_at == "inlet"``; otherwise the
   inlet pressure is shot (secant, brentq fallback) so the outlet pressure is met.
10. Closures by regime (``closures=``, :mod:`predictor.closures`, docs/flow_closures.md): each
   straight's regime (coarse non-vertical, clustered vertical fines, dilute) selects a closure object
   that may scale the drag (cluster heterogeneity, Patience et al. 1992), add a resistance per unit
   solids mass (suspension work, Weber 1981; with ``"by_regime_strand"`` also the sliding layer below the
   pick-up velocity) and replace u_t in Yang's friction; ``"homogeneous"`` (default, as calibrated) adds
   nothing. With ``"by_regime"`` bends without a given velocity ratio use the sliding-with-drag closure. ``FlowSolution.settings["closures"]`` records each straight's.
11. After a bend (``post_bend_impacts``, from the machine functions: :func:`predictor.forecast.post_bend_impacts_of`):
   the particles thrown against the wall by the bend keep bouncing along the straight after it,
   N_inf exp(-x/lambda) / lambda excess impacts per metre at distance x from the bend exit, and each
   takes axial momentum from the particle: at a sliding contact the tangential velocity falls by
   dv = mu (1 + e) v_n, at most 2/7 of it (rolling without slip; Crowe, Sommerfeld & Tsuji 1998,
   eq. 7.40-7.43, the rebound of predictor.bend_model), with e, mu the DEM's particle-wall contact
   law and v_n the mean normal velocity of those impacts. The loss per unit solids mass,
   N_inf exp(-x/lambda) / lambda u_i dv_i, adds to the wall friction (and so to the pressure drop).
   Without it the 1D particles re-accelerate after a bend as if nothing hit them: 12-13 m/s mean
   axial speed over the first metre at 20 m/s, where the CFD-DEM's are at 6.4-7.9 m/s.

Numerics: every straight is integrated on its own, so every segment start and end is a
station, with ``scipy.integrate.odeint`` (LSODA, stiff/non-stiff switching; its Fortran loop
has no per-step Python overhead, about 2x faster than ``solve_ivp``) or, with
``method="RK45"``/``"LSODA"``/..., ``scipy.integrate.solve_ivp``. ``max_step_m`` caps the step.
Stations: a grid every ``station_spacing_m`` (default max(10 D, L/4000)) plus a geometric
cluster (D/4, D/2, D, 2D, ...) at each straight's start for the acceleration zones (plus the
solver steps with solve_ivp); bends get at least 5 stations. State y = [P_in,seg - P, u_i],
relative tolerance ``rtol`` (default 1e-5, i.e. about 1e-5 of the pressure drop).
Cost (2-core machine under load): 1 km, 20 bends, 5 classes: ~30 ms with the inlet pressure
given, ~90 ms when the outlet pressure is shot (3 coarse + 1 fine march).
"""
from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from fluids.fittings import bend_rounded
from fluids.friction import friction_factor
from scipy.integrate import ODEintWarning, odeint, solve_ivp
from scipy.optimize import brentq

from .closures import get_selector, straight_regime
from .drag import drag_coefficient, haider_levenspiel_coefficients, terminal_velocity_kunii_levenspiel_mps
from .layout import G_MPS2, Bend, Layout, Solids
from .regime import RegimeError

__all__ = ["FlowSolution", "solve_flow", "gas_friction_factor_darcy", "bend_loss_coefficient",
           "gas_only_pressure_drop_Pa", "darcy_weisbach_pressure_drop_Pa", "sliding_bend_velocity_ratio",
           "solids_friction_fanning", "centreline_of", "FlowError"]

U_STALL_MPS = 1e-3
_WARNINGS_LOCK = threading.Lock()  # flows solved in threads (calibration) share the warning filters


class FlowError(RegimeError):
    """The 1D flow cannot be solved as dilute phase (particles stall, gas reaches the sonic limit)."""


class _OutOfPressure(FlowError):
    """The march ran out of pressure (sonic limit or P <= 0) before the outlet."""


# --------------------------------------------------------------------------- pure helpers
_CENTRELINES: dict = {}


def centreline_of(layout: Layout):
    """layout.centreline(), cached on the geometry (segments, diameter, heading): the fold-back check costs ~10 ms."""
    try:
        key = (layout.segments, layout.pipe.diameter_m, layout.heading_deg, layout.source)
        hash(key)
    except TypeError:
        return layout.centreline()
    cl = _CENTRELINES.get(key)
    if cl is None:
        if len(_CENTRELINES) > 64:
            _CENTRELINES.clear()
        cl = _CENTRELINES[key] = layout.centreline()
    return cl


def gas_friction_factor_darcy(Re: float, roughness_m: float, D_m: float) -> float:
    """Darcy friction factor f_D = 4 f_Fanning, Colebrook (fluids.friction.friction_factor, Method='Colebrook'; laminar 64/Re below Re = 2040)."""
    return float(friction_factor(Re, eD=roughness_m / D_m, Method="Colebrook"))


def darcy_weisbach_pressure_drop_Pa(L_m: float, D_m: float, rho_kgpm3: float, u_mps: float, f_darcy: float) -> float:
    """Darcy-Weisbach dP = f_D (L/D) rho u^2 / 2 (incompressible)."""
    return f_darcy * L_m / D_m * 0.5 * rho_kgpm3 * u_mps ** 2


def bend_loss_coefficient(D_m: float, deflection_deg: float, radius_m: float, Re: float,
                          roughness_m: float = 0.0, method: str = "Rennels") -> float:
    """Bend loss coefficient K of dP = 1/2 rho v^2 K: fluids.fittings.bend_rounded(D, angle, rc=R, Re=Re, roughness, method) (Rennels 2012 by default)."""
    return float(bend_rounded(D_m, deflection_deg, rc=radius_m, Re=Re, roughness=roughness_m, method=method))


def sliding_bend_velocity_ratio(mu_wall: float) -> Callable[[float, float, float], float]:
    """Classical sliding law for particles on the outer bend wall: du/dtheta = -mu_w u, so eta = u_out/u_in = exp(-mu_w theta) (model_reference.md 3.3 [R])."""
    def eta(d_m: float, u_gas_mps: float, deflection_deg: float) -> float:
        return math.exp(-mu_wall * math.radians(deflection_deg))
    return eta


def solids_friction_fanning(u_p_mps, slip_mps, u_t_mps, eps: float, sin_theta: float, D_m: float):
    """Solids wall friction (Fanning, F_wp = 2 f_s rho_p alpha u_p^2 / D): f_s = cos^2 f_KS + sin^2 f_Yang, f_KS = 0.0285 sqrt(gD)/u_p (Konno & Saito 1969), f_Yang = 0.00315 (1-eps)/eps^3 [(1-eps) u_t/|slip|]^-0.979 (Yang 1978) [R]."""
    s2 = sin_theta * sin_theta
    f = (1.0 - s2) * 0.0285 * math.sqrt(G_MPS2 * D_m) / u_p_mps
    if s2 > 0.0:
        a = max(1.0 - eps, 0.0)
        if a > 0.0:
            ratio = a * u_t_mps / np.maximum(np.abs(slip_mps), 1e-9)
            f = f + s2 * 0.00315 * a / eps ** 3 * ratio ** -0.979
    return f


# --------------------------------------------------------------------------- solution
@dataclass(frozen=True)
class FlowSolution:
    """Stations along the line (strictly increasing s; a junction station belongs to the
    segment that starts there, the line end to the last segment) with the gas state, the
    particle velocity of each size class and the bend data. Interpolate with the methods."""

    s_m: np.ndarray              # stations (n,), include every segment start/end
    segment_index: np.ndarray    # (n,) int
    P_Pa: np.ndarray             # (n,) absolute pressure
    rho_g_kgpm3: np.ndarray      # (n,)
    u_g_mps: np.ndarray          # (n,) superficial gas velocity (the machine-function velocity)
    u_g_interstitial_mps: np.ndarray  # (n,) u_g / eps
    d_class_m: np.ndarray        # (m,) representative diameters of the size classes
    u_p_mps: np.ndarray          # (m, n) particle velocity per class
    alpha_s: np.ndarray          # (n,) total solids volume fraction
    pressure_drop_Pa: float      # inlet - outlet
    bend_inlet_u_g_mps: dict     # segment index -> superficial gas velocity at bend entry
    solids_loading_ratio: float  # solids / gas mass flow
    gas_mass_flow_kgps: float = 0.0
    solids_mass_flow_class_kgps: np.ndarray = field(default_factory=lambda: np.empty(0))
    bend_K: dict = field(default_factory=dict)                 # segment index -> loss coefficient
    bend_pressure_drop_Pa: dict = field(default_factory=dict)  # segment index -> 1/2 rho u^2 K
    bend_velocity_ratio: dict = field(default_factory=dict)    # segment index -> eta per class (m,)
    friction_factor_darcy: float = 0.0
    segment_s_edges_m: np.ndarray = field(default_factory=lambda: np.empty(0))
    settings: dict = field(default_factory=dict)

    @property
    def inlet_pressure_Pa(self) -> float:
        return float(self.P_Pa[0])

    @property
    def outlet_pressure_Pa(self) -> float:
        return float(self.P_Pa[-1])

    def _interp_s(self, values: np.ndarray, s) -> np.ndarray:
        return np.interp(np.asarray(s, dtype=float), self.s_m, values)

    def gas_velocity(self, s_m) -> np.ndarray:
        """Superficial gas velocity at s (linear between stations), m/s."""
        return self._interp_s(self.u_g_mps, s_m)

    def solids_fraction(self, s_m) -> np.ndarray:
        """Total solids volume fraction at s."""
        return self._interp_s(self.alpha_s, s_m)

    def pressure(self, s_m) -> np.ndarray:
        return self._interp_s(self.P_Pa, s_m)

    def particle_velocity(self, d_m, s_m) -> np.ndarray:
        """Particle velocity for diameters d at arc lengths s (broadcast together): linear in s
        between stations, linear in log d between classes, flat outside the class range."""
        d, s = np.broadcast_arrays(np.asarray(d_m, dtype=float), np.asarray(s_m, dtype=float))
        shape = d.shape
        d, s = d.ravel(), s.ravel()
        m = len(self.d_class_m)
        if m == 0:
            raise ValueError("this flow solution has no particle size classes")
        per_class = np.empty((m, len(s)))
        for i in range(m):
            per_class[i] = np.interp(s, self.s_m, self.u_p_mps[i])
        if m == 1:
            return per_class[0].reshape(shape)
        ld = np.log(self.d_class_m)
        x = np.clip(np.log(np.maximum(d, 1e-300)), ld[0], ld[-1])
        j = np.clip(np.searchsorted(ld, x, side="right") - 1, 0, m - 2)
        w = (x - ld[j]) / (ld[j + 1] - ld[j])
        cols = np.arange(len(s))
        out = (1.0 - w) * per_class[j, cols] + w * per_class[j + 1, cols]
        return out.reshape(shape)

    def residence_time_s(self, d_m: float, s_start_m: float, s_end_m: float) -> float:
        """Travel time of a particle of diameter d from s_start to s_end: int ds / u_p (trapezoidal on the stations)."""
        a, b = float(s_start_m), float(s_end_m)
        inner = self.s_m[(self.s_m > a) & (self.s_m < b)]
        s = np.concatenate(([a], inner, [b]))
        u = self.particle_velocity(np.full_like(s, float(d_m)), s)
        return float(np.trapezoid(1.0 / u, s)) if hasattr(np, "trapezoid") else float(np.trapz(1.0 / u, s))


# --------------------------------------------------------------------------- solver
def _class_setup(layout: Layout, d_class_m) -> tuple[np.ndarray, np.ndarray]:
    psd = layout.solids.psd
    mid = psd.mid_m
    w = np.asarray(psd.mass_fractions, dtype=float)
    if d_class_m is None:
        return mid.copy(), layout.solids.mass_flow_kgps * w
    d = np.sort(np.atleast_1d(np.asarray(d_class_m, dtype=float)))
    if d.size == 0:
        return d, np.empty(0)
    if np.any(d <= 0):
        raise ValueError("d_class_m must be positive")
    # each PSD class's mass goes to the nearest given class in log d
    k = np.abs(np.log(mid)[:, None] - np.log(d)[None, :]).argmin(axis=1)
    m = np.zeros(len(d))
    np.add.at(m, k, layout.solids.mass_flow_kgps * w)
    return d, m


ROLLING_SHARE = 2.0 / 7.0   # tangential velocity a sphere loses at most in a contact (rolling without slip)


def solve_flow(layout: Layout, material, *, bend_velocity_ratio: Callable | None = None,
               solids_friction_factor: float = 1.0, d_class_m=None, max_step_m: float | None = None,
               voidage_exponent: float = 2.65, inlet_particle_velocity_ratio: float | None = None,
               max_inlet_solids_fraction: float = 0.2, bend_loss_method: str = "Rennels",
               station_spacing_m: float | None = None, method: str = "odeint", rtol: float = 1e-5,
               closures="homogeneous", post_bend_impacts: Callable | None = None) -> FlowSolution:
    """Solve the steady 1D gas-solid flow of ``layout`` (see the module docstring for the model).

    ``closures`` picks the closure of each straight from its regime (:mod:`predictor.closures`:
    ``"homogeneous"``, the default the rig is calibrated with, or ``"by_regime"``; or a selector object).
    ``post_bend_impacts(d_m (m,), u_gas_mps, deflection_deg) -> (N_inf, lambda_m, dv_mps)`` (each (m,)):
    the excess wall impacts of a straight after a bend of that deflection and the axial velocity each
    takes when sliding, mu (1 + e) v_n (assumption 11; capped at 2/7 of the particle velocity in the
    march); None: no such loss.
    ``material`` may be None only when there are no size classes (gas-only line). Raises
    :class:`FlowError` (a :class:`~predictor.regime.RegimeError`) when particles stall or the
    gas reaches the isothermal sonic limit.
    """
    d_class, m_class = _class_setup(layout, d_class_m)
    if len(d_class) and material is None:
        raise ValueError("solve_flow needs a material when there are particle size classes")
    if solids_friction_factor < 0:
        raise ValueError("solids_friction_factor must be >= 0")
    cl = centreline_of(layout)
    D = layout.pipe.diameter_m
    L_total = cl.length_m
    ds = station_spacing_m if station_spacing_m is not None else max(10.0 * D, L_total / 4000.0)
    eta_from_closure = bend_velocity_ratio is None and hasattr(get_selector(closures), "bend_velocity_ratio")
    if bend_velocity_ratio is None and len(d_class):
        bend_velocity_ratio = sliding_bend_velocity_ratio(material.dem.friction_pw)
    opts = dict(d_class=d_class, m_class=m_class, cl=cl, ds=ds, eta_fn=bend_velocity_ratio,
                k_sf=solids_friction_factor, n_void=voidage_exponent,
                r0=layout.solids.feed_velocity_ratio if inlet_particle_velocity_ratio is None else inlet_particle_velocity_ratio,
                a0=max_inlet_solids_fraction, bend_method=bend_loss_method, method=method, rtol=rtol,
                max_step=max_step_m if max_step_m else np.inf, material=material,
                selector=get_selector(closures), eta_from_closure=eta_from_closure, pb_fn=post_bend_impacts)
    gas = layout.gas
    if gas.pressure_at == "inlet":
        sol = _march(layout, gas.pressure_Pa, opts)
    else:
        sol = _shoot(layout, gas.pressure_Pa, opts)
    return sol


def _shoot(layout: Layout, P_out: float, opts: dict) -> FlowSolution:
    """Inlet pressure such that the outlet pressure is P_out. Secant iteration on the march,
    first with coarse marches (rtol 1e-3) until the residual is within their accuracy, then
    with the requested rtol; the start is a gas-only Darcy estimate on the high side (raised
    while the march runs out of pressure); brentq on a bracket is the fallback."""
    coarse = dict(opts, rtol=max(opts["rtol"], 1e-3))

    def resid(P_in, fine=True):
        sol = _march(layout, P_in, opts if fine else coarse)
        return sol.P_Pa[-1] - P_out, sol

    D, A = layout.pipe.diameter_m, layout.pipe.area_m2
    rho = layout.gas.density_kgpm3(P_out)
    m_g = layout.gas_mass_flow_kgps(P_out)
    u = m_g / (rho * A)
    fD = gas_friction_factor_darcy(m_g * D / (A * layout.gas.viscosity_Pas), layout.pipe.roughness_m, D)
    n_bends = sum(isinstance(sg, Bend) for sg in layout.segments)
    slr = float(np.sum(opts["m_class"])) / m_g
    # start on the high side: far from the sonic limit P_out(P_in) is nearly linear
    dp = 2.0 * (fD * opts["cl"].length_m / D + 0.3 * n_bends) * 0.5 * rho * u * u * (1.0 + 0.5 * slr)
    x = P_out + dp
    hist: list[tuple[float, float, bool]] = []
    fine = coarse["rtol"] == opts["rtol"]
    slope = None
    for _ in range(60):
        try:
            r, sol = resid(x, fine)
        except _OutOfPressure as exc:
            good = [h for h in hist if h[0] > x]
            if good:  # step back towards the last inlet pressure that worked
                x = 0.5 * (x + min(h[0] for h in good))
                continue
            if x > 100.0 * P_out:
                raise FlowError(f"no inlet pressure up to {x:.3g} Pa carries this flow to the outlet pressure "
                                f"{P_out:.6g} Pa ({exc}): lower the gas velocity or the solids flow, or use a wider or shorter pipe") from None
            dp = 2.0 * dp + 0.05 * P_out
            x = P_out + dp
            continue
        hist.append((x, r, fine))
        drop = abs(x - P_out)
        if fine and abs(r) <= max(1e-9 * P_out, 0.5 * opts["rtol"] * drop):
            return sol
        same = [h for h in hist if h[2] == fine]  # never mix coarse and fine residuals in a secant
        if len(same) >= 2 and same[-1][1] != same[-2][1]:
            (xa, ra, _), (xb, rb, _) = same[-2], same[-1]
            slope = (rb - ra) / (xb - xa)
        elif slope is None:
            # first step: dP_out/dP_in ~ P_in/P_out at fixed gas mass flow (capped), ~1 at fixed inlet velocity
            slope = min(x / max(r + P_out, 1e-9), 3.0) if layout.gas.mass_flow_kgps is not None else 1.0
        if not fine and abs(r) <= 5.0 * coarse["rtol"] * drop:
            fine = True
        x = max(x - r / slope, P_out * (1.0 + 1e-9))
    # fallback: bracket and brentq
    lo, hi = P_out, max(h[0] for h in hist) if hist else P_out + dp
    while True:
        try:
            if resid(hi)[0] > 0:
                break
        except _OutOfPressure:
            pass
        if hi > 100.0 * P_out:
            raise FlowError(f"the outlet pressure {P_out:.6g} Pa cannot be met: lower the gas velocity or the solids flow")
        hi = P_out + 2.0 * (hi - P_out) + 0.05 * P_out
    x = brentq(lambda p: resid(p)[0] if p > lo else -P_out, lo, hi, xtol=1e-9 * P_out)
    return resid(x)[1]


def _march(layout: Layout, P_in: float, o: dict) -> FlowSolution:
    """March the flow from the inlet pressure P_in through the segments in order: each bend by its
    loss coefficient and velocity ratio, each straight by integrating its momentum equations; the
    junction station belongs to the later segment."""
    cl = o["cl"]
    k = _line_constants(layout, P_in, o)
    u0 = _inlet_particle_velocity(P_in, k, o)
    s_list, seg_list, P_list, U_list = [], [], [], []
    bend_u, bend_K, bend_dp, bend_eta, seg_closure = {}, {}, {}, {}, {}
    P_cur, u_cur = P_in, u0
    th_up = None   # deflection of the bend just upstream of a straight

    for g, seg in zip(cl.segments, layout.segments):
        if g.kind == "bend":
            P, U, sl, bend = _march_bend(layout, g, P_cur, u_cur, o, k)
            bend_u[g.index], bend_K[g.index], bend_dp[g.index], bend_eta[g.index] = bend
            th_up = float(seg.deflection_deg)
        else:
            P, U, sl, seg_closure[g.index] = _march_straight(g, P_cur, u_cur, o, k, th_up)
            th_up = None
        if np.any(P <= 0):
            raise _OutOfPressure(f"pressure falls to zero in segment {g.index}: the line is too long or the gas too fast for this outlet pressure")
        start = 0 if not s_list else 1  # the junction station belongs to the later segment
        if s_list:
            seg_list[-1][-1] = g.index
        s_list.append(g.s_start_m + sl[start:])
        seg_list.append(np.full(len(sl) - start, g.index))
        P_list.append(P[start:])
        U_list.append(U[:, start:])
        P_cur, u_cur = float(P[-1]), U[:, -1].copy()

    return _flow_solution(cl, o, k, (s_list, seg_list, P_list, U_list), (bend_u, bend_K, bend_dp, bend_eta),
                          seg_closure)


def _line_constants(layout: Layout, P_in: float, o: dict) -> dict:
    """What every segment of the march needs: pipe, gas (isothermal R T, viscosity, mass flux, Darcy
    friction factor at the constant pipe Reynolds number), size classes and the material's particles."""
    D = layout.pipe.diameter_m
    A = layout.pipe.area_m2
    gas = layout.gas
    RT = gas.gas_constant_JpkgK * gas.temperature_K
    mu = gas.viscosity_Pas
    m_g = layout.gas_mass_flow_kgps(P_in)
    Gg = m_g / A
    d = o["d_class"]
    m_cls = o["m_class"]
    Gi = m_cls / A
    mat = o["material"]
    rho_p = mat.density_kgpm3 if mat is not None else 1.0
    phi = mat.sphericity if mat is not None else 1.0
    n_void = o["n_void"]
    k_sf = o["k_sf"]
    Re_pipe = m_g * D / (A * mu)
    fD = gas_friction_factor_darcy(Re_pipe, layout.pipe.roughness_m, D)
    return dict(D=D, A=A, RT=RT, mu=mu, m_g=m_g, Gg=Gg, d=d, m_cls=m_cls, Gi=Gi, mat=mat, rho_p=rho_p, phi=phi,
                n_void=n_void, k_sf=k_sf, Re_pipe=Re_pipe, fD=fD)


def _inlet_particle_velocity(P_in: float, k: dict, o: dict) -> np.ndarray:
    """Feed velocity of every class (assumption 7): max(r0 v, the velocity that keeps the inlet solids
    fraction <= a0, 10 U_STALL_MPS), all classes at one velocity."""
    d, Gi, rho_p = k["d"], k["Gi"], k["rho_p"]
    rho0 = P_in / k["RT"]
    v0 = k["Gg"] / rho0
    u_alpha = Gi.sum() / (rho_p * o["a0"]) if len(d) else 0.0  # all classes at one velocity
    return np.full(len(d), max(o["r0"] * v0, u_alpha, 10 * U_STALL_MPS))


def _march_bend(layout: Layout, g, P_cur: float, u_cur: np.ndarray, o: dict, k: dict):
    """One bend (assumption 8): the gas loses 1/2 rho_g u_g^2 K spread over the arc plus its hydrostatic
    head, the particles fall geometrically to eta u_in. Returns P, U, stations and (u_g, K, dP_K, eta)."""
    D, RT, Gg, d = k["D"], k["RT"], k["Gg"], k["d"]
    L = g.length_m
    rho_b = P_cur / RT
    ug_b = Gg / rho_b
    K = bend_loss_coefficient(D, math.degrees(g.deflection_rad), g.radius_m, k["Re_pipe"],
                              layout.pipe.roughness_m, o["bend_method"])
    dP_K = 0.5 * rho_b * ug_b ** 2 * K
    eta = _bend_velocity_ratios(g, u_cur, ug_b, rho_b, o, k)
    n = max(5, int(math.ceil(L / o["ds"])) + 1)
    sl = np.linspace(0.0, L, n)
    z = g.point(sl)[:, 2]
    P = P_cur - dP_K * sl / L - rho_b * G_MPS2 * (z - z[0])
    U = u_cur[:, None] * eta[:, None] ** (sl[None, :] / L)
    return P, U, sl, (ug_b, K, dP_K, eta)


def _bend_velocity_ratios(g, u_cur: np.ndarray, ug_b: float, rho_b: float, o: dict, k: dict) -> np.ndarray:
    """eta = u_out / u_in per class: from the selector's bend closure, or from the given
    bend_velocity_ratio (checked 0 < eta, capped at 1)."""
    d = k["d"]
    if len(d) and o["eta_from_closure"]:
        eta = _bend_eta_closure(o["selector"], u_cur, ug_b, rho_b, g, d, k["rho_p"], k["phi"], k["mu"],
                                k["mat"].dem.friction_pw)
    elif len(d):
        eta = np.array([float(o["eta_fn"](float(di), ug_b, math.degrees(g.deflection_rad))) for di in d])
        if np.any(~np.isfinite(eta)) or np.any(eta <= 0):
            raise ValueError(f"bend_velocity_ratio returned {eta} for segment {g.index}; needs 0 < eta")
        eta = np.minimum(eta, 1.0)
    else:
        eta = np.empty(0)
    return eta


def _march_straight(g, P_cur: float, u_cur: np.ndarray, o: dict, k: dict, th_up: float | None = None):
    """One straight: its regime from the entry state, then the integration with the regime's closure
    (and, after a bend of deflection ``th_up``, the axial loss of its excess wall impacts).
    Returns P, U, stations and (regime, closure name)."""
    RT, mu, Gg, Gi, d, rho_p, phi, mat = k["RT"], k["mu"], k["Gg"], k["Gi"], k["d"], k["rho_p"], k["phi"], k["mat"]
    sin_t = float(g.t_start[2])
    regime = _straight_regime_at(P_cur / RT, Gg, Gi, d, rho_p, phi, mu, sin_t)
    c = dict(RT=RT, mu=mu, Gg=Gg, Gi=Gi, d=d, rho_p=rho_p, phi=phi, n_void=k["n_void"], k_sf=k["k_sf"],
             fD=k["fD"], D=k["D"], seg=g.index, s0=g.s_start_m, regime=regime, selector=o["selector"],
             mu_w=mat.dem.friction_pw if mat is not None else 0.5)
    c["post_bend"] = None
    if th_up is not None and o.get("pb_fn") is not None and len(d):
        u_g = Gg / (P_cur / RT)
        c["post_bend"] = [np.asarray(x, float).tolist() for x in o["pb_fn"](np.asarray(d, float), u_g, th_up)]
    P, U, sl = _integrate_straight(P_cur, u_cur, g.length_m, sin_t, o, c)
    return P, U, sl, (regime, c["closure_name"])


def _flow_solution(cl, o: dict, k: dict, lists: tuple, bends: tuple, seg_closure: dict) -> FlowSolution:
    """The FlowSolution from the marched segments' stations: gas density and velocities, solids fraction."""
    s_list, seg_list, P_list, U_list = lists
    bend_u, bend_K, bend_dp, bend_eta = bends
    RT, Gg, Gi, d, rho_p, m_cls, m_g = k["RT"], k["Gg"], k["Gi"], k["d"], k["rho_p"], k["m_cls"], k["m_g"]
    s = np.concatenate(s_list)
    seg_idx = np.concatenate(seg_list).astype(int)
    seg_idx[-1] = cl.segments[-1].index
    Pn = np.concatenate(P_list)
    Un = np.concatenate(U_list, axis=1) if len(d) else np.empty((0, len(s)))
    rho = Pn / RT
    alpha = (Gi[:, None] / (rho_p * Un)).sum(axis=0) if len(d) else np.zeros(len(s))
    ug = Gg / rho
    return FlowSolution(
        s_m=s, segment_index=seg_idx, P_Pa=Pn, rho_g_kgpm3=rho, u_g_mps=ug,
        u_g_interstitial_mps=ug / (1.0 - alpha), d_class_m=d.copy(), u_p_mps=Un, alpha_s=alpha,
        pressure_drop_Pa=float(Pn[0] - Pn[-1]), bend_inlet_u_g_mps=bend_u,
        solids_loading_ratio=float(m_cls.sum() / m_g), gas_mass_flow_kgps=float(m_g),
        solids_mass_flow_class_kgps=m_cls.copy(), bend_K=bend_K, bend_pressure_drop_Pa=bend_dp,
        bend_velocity_ratio=bend_eta, friction_factor_darcy=k["fD"], segment_s_edges_m=cl.s_edges_m,
        settings=dict(solids_friction_factor=k["k_sf"], voidage_exponent=k["n_void"],
                      inlet_particle_velocity_ratio=o["r0"], bend_loss_method=o["bend_method"],
                      method=o["method"], rtol=o["rtol"], station_spacing_m=o["ds"],
                      closure_selector=getattr(o["selector"], "name", str(o["selector"])),
                      closures={i: {"regime": r, "closure": n} for i, (r, n) in seg_closure.items()}),
    )


def _bend_eta_closure(selector, u_in: np.ndarray, u_g_mps: float, rho_g: float, g, d: np.ndarray, rho_p: float,
                      phi: float, mu: float, mu_wall: float) -> np.ndarray:
    """Velocity ratio per class from the selector's bend closure, with the single-particle Haider-Levenspiel
    drag per unit mass a_D(w) = 3/4 C_D(Re) rho_g |w| w / (rho_p d) at the bend-entry gas state."""
    out = np.empty(len(d))
    for k, dk in enumerate(d):
        def a_D(w, dk=float(dk)):
            Re = max(rho_g * abs(w) * dk / mu, 1e-12)
            return 0.75 * float(drag_coefficient(Re, phi)) * rho_g * abs(w) * w / (rho_p * dk)
        out[k] = selector.bend_velocity_ratio(float(u_in[k]), u_g_mps, g.radius_m, g.deflection_rad, mu_wall, a_D)
    return out


def _straight_regime_at(rho_g: float, Gg: float, Gi: np.ndarray, d: np.ndarray, rho_p: float, phi: float,
                        mu: float, sin_t: float) -> str:
    """Regime of a straight from its entry state (predictor.closures.straight_regime): mass-mean size and
    the developed solids fraction with single-particle slip, sum G_i / (rho_p max(v - u_t,i, 0.05 v)) (vertical),
    sum G_i / (rho_p v) otherwise."""
    if len(d) == 0 or float(np.sum(Gi)) <= 0.0:
        return "dilute"
    v = Gg / rho_g
    ut = np.atleast_1d(terminal_velocity_kunii_levenspiel_mps(d, rho_p, rho_g, mu, phi))
    u_dev = np.maximum(v - ut * max(sin_t, 0.0), 0.05 * v)
    alpha = float(np.sum(Gi / (rho_p * u_dev)))
    d_mean = float(np.sum(Gi * d) / np.sum(Gi))
    return straight_regime(sin_t, d_mean, rho_p, rho_g, alpha)


def _integrate_straight(P0: float, u0: np.ndarray, L: float, sin_t: float, o: dict, c: dict):
    """One straight: solve_ivp on y = [P0 - P, u_1..u_m]. The right-hand side loops over the
    classes in plain Python floats (faster than numpy for a handful of classes)."""
    k = _straight_coefficients(sin_t, c)
    P0 = float(P0)
    clo = _straight_closure(sin_t, c, k)
    rhs = _straight_rhs(P0, k, clo)
    sl, Y, ok, msg = _solve_straight_ode(rhs, P0, u0, L, o, c["D"], k["m"])
    _check_straight_solution(P0, Y, sl, ok, msg, sin_t, c)
    P = P0 - Y[0]
    U = np.maximum(Y[1:], U_STALL_MPS) if k["m"] else np.empty((0, len(sl)))
    return P, U, sl


def _straight_coefficients(sin_t: float, c: dict) -> dict:
    """The constants of a straight's right-hand side, in plain Python floats where the loop uses them:
    wall friction (Konno & Saito, Yang), Haider-Levenspiel drag and Kunii-Levenspiel u_t pieces."""
    RT, mu, Gg, d = c["RT"], c["mu"], c["Gg"], c["d"]
    rho_p, phi, n_void, k_sf, fD, D = c["rho_p"], c["phi"], c["n_void"], c["k_sf"], c["fD"], c["D"]
    m = len(d)
    g_sin = G_MPS2 * sin_t
    sin2 = sin_t * sin_t
    fwg = fD / (2.0 * D)
    # Konno & Saito: 2 k f_KS u^2 / D = k_ks * u  (per unit solids mass)
    k_ks = (1.0 - sin2) * k_sf * 2.0 * 0.0285 * math.sqrt(G_MPS2 * D) / D
    k_y = sin2 * k_sf * 2.0 * 0.00315 / D
    yang = k_y > 0.0
    hA, hB, hC, hD = haider_levenspiel_coefficients(phi) if phi < 1.0 else (0.1806, 0.6459, 0.4251, 6880.95)
    Gi_rp = [float(x) / rho_p for x in c["Gi"]]
    RT, mu, Gg, rho_p = float(RT), float(mu), float(Gg), float(rho_p)
    g_sin, fwg = float(g_sin), float(fwg)
    dl = [float(x) for x in d]
    re_k = [x / mu for x in dl]              # Re = rho |slip| d / mu
    dr_k = [0.75 / (rho_p * x) for x in dl]  # drag per unit solids mass: 3/4 C_D rho |slip| slip / (rho_p d)
    # Kunii-Levenspiel explicit u_t (for Yang's vertical friction), pieces independent of rho_g
    kl = 2.335 - 1.744 * phi
    # after a bend: N_inf exp(-s/lambda)/lambda excess impacts per metre, each taking dv (assumption 11)
    pb = c.get("post_bend")
    pb_k = None if pb is None else [(n / lam, 1.0 / lam, dv) for n, lam, dv in zip(*pb)]
    return dict(RT=RT, mu=mu, Gg=Gg, rho_p=rho_p, phi=phi, n_void=n_void, D=D, m=m, g_sin=g_sin, fwg=fwg,
                k_ks=k_ks, k_y=k_y, yang=yang, hA=hA, hB=hB, hC=hC, hD=hD, Gi_rp=Gi_rp, dl=dl, re_k=re_k,
                dr_k=dr_k, kl=kl, pb_k=pb_k)


def _straight_closure(sin_t: float, c: dict, k: dict):
    """The straight's regime closure from the selector (None when it adds nothing); records its name
    in ``c["closure_name"]``. A closure may need the single-particle drag and the straight's state
    (StrandLayer: the switch-over velocities per class)."""
    hA, hB, hC, hD, re_k, dr_k = k["hA"], k["hB"], k["hC"], k["hD"], k["re_k"], k["dr_k"]
    D, d = k["D"], c["d"]

    def drag_at(i, rho, w):  # single-particle drag per unit solids mass at slip w (voidage factor left out)
        Re = rho * re_k[i] * w
        return dr_k[i] * (24.0 / Re * (1.0 + hA * Re ** hB) + hC / (1.0 + hD / Re)) * rho * w * w

    # what a closure may need of the straight (StrandLayer: the switch-over velocities per class)
    m_s = float(np.sum(c["Gi"])) * math.pi / 4.0 * D * D
    state = dict(d_m=k["dl"], m_s_kgps=m_s, d_mean_m=float(np.sum(c["Gi"] * d) / np.sum(c["Gi"])) if m_s > 0 else 0.0,
                 rho_p_kgpm3=k["rho_p"], mu_Pas=k["mu"], sphericity=k["phi"], mu_wall=c["mu_w"])
    closure = c["selector"].select(c["regime"], sin_t, D, drag_at, state=state)
    c["closure_name"] = closure.name
    return closure if getattr(closure, "active", True) else None


def _straight_rhs(P0: float, k: dict, clo):
    """dy/ds of a straight, y = [P0 - P, u_1..u_m]: the gas and solids momentum equations solved
    together for dP/ds and du_i/ds (module docstring, assumptions 3-6 and 10)."""
    RT, mu, Gg, rho_p, n_void, m = k["RT"], k["mu"], k["Gg"], k["rho_p"], k["n_void"], k["m"]
    g_sin, fwg, k_ks, k_y, yang, kl = k["g_sin"], k["fwg"], k["k_ks"], k["k_y"], k["yang"], k["kl"]
    hA, hB, hC, hD = k["hA"], k["hB"], k["hC"], k["hD"]
    Gi_rp, dl, re_k, dr_k = k["Gi_rp"], k["dl"], k["re_k"], k["dr_k"]
    pb_k = k.get("pb_k")
    rng = range(m)
    u_floor = U_STALL_MPS
    P_min = 1e-3 * P0

    def rhs(s, y):
        yl = y.tolist()  # plain floats: numpy scalar arithmetic is several times slower
        P = P0 - yl[0]
        if P < P_min:  # only on trial states; checked on the output
            P = P_min
        rho = P / RT
        uu = yl[1:]
        a_tot = 0.0
        for i in rng:
            if uu[i] < u_floor:
                uu[i] = u_floor
            a_tot += Gi_rp[i] / uu[i]
        eps = 1.0 - a_tot
        if eps < 0.05:  # only reached on trial states of the solver; checked on the output
            eps = 0.05
        v = Gg / (rho * eps)
        vf = eps ** (-n_void) if n_void else 1.0
        use_y = yang and a_tot > 0.0
        if use_y or clo is not None:
            dr = rho_p - rho
            d_star_k = (G_MPS2 * rho * dr / (mu * mu)) ** (1.0 / 3.0)
            ut_k = (mu * G_MPS2 * dr / (rho * rho)) ** (1.0 / 3.0)
            fy0 = k_y * a_tot / (eps * eps * eps)
        sum_drag = 0.0
        cc = 0.0
        e = 0.0
        out = [0.0] * (m + 1)
        rho_vf = rho * vf
        for i in rng:
            ui = uu[i]
            slip = v - ui
            aslip = slip if slip >= 0.0 else -slip
            if aslip > 0.0:
                Re = rho * re_k[i] * aslip
                fdr = dr_k[i] * (24.0 / Re * (1.0 + hA * Re ** hB) + hC / (1.0 + hD / Re)) * rho_vf * aslip * slip
            else:
                fdr = 0.0
            fw = k_ks * ui
            if pb_k is not None:   # excess impacts per second x axial velocity taken by each
                a_pb, il_pb, dv_pb = pb_k[i]
                fw += a_pb * math.exp(-s * il_pb) * ui * min(dv_pb, ROLLING_SHARE * ui)
            if use_y or clo is not None:
                ds_ = dl[i] * d_star_k
                ut = ut_k / (18.0 / (ds_ * ds_) + kl / math.sqrt(ds_))
            if use_y:  # the closure's settling velocity (clusters settle faster than single particles)
                ut_y = ut if clo is None else clo.settling_velocity_mps(ut, v, eps)
                fw += fy0 * (a_tot * ut_y / (aslip if aslip > 1e-9 else 1e-9)) ** -0.979 * ui * ui
            if clo is not None:  # the straight's regime closure (predictor.closures)
                fw += clo.extra_resistance_mps2(i, ui, v, ut, rho, eps)
                fdr *= clo.drag_factor(i, rho, v, ut, eps, fw + g_sin, vf)
            inv = 1.0 / ui
            ai = (fdr - fw - g_sin) * inv
            out[i + 1] = ai
            al = Gi_rp[i] * inv
            sum_drag += al * fdr
            cc += al * ai * inv
            e -= al * inv * inv
        e /= rho_p
        R = rho_p * sum_drag + fwg * rho * v * v + eps * rho * g_sin
        Gv = Gg * v
        den = eps - Gv / P - Gv * e / eps
        if den < 1e-3:  # near the sonic limit; checked on the output
            den = 1e-3
        Pp = (-R + Gv * cc / eps) / den
        out[0] = -Pp
        bfac = -Pp / rho_p
        for i in rng:
            out[i + 1] += bfac / uu[i]
        return out

    return rhs


def _solve_straight_ode(rhs, P0: float, u0: np.ndarray, L: float, o: dict, D: float, m: int):
    """Integrate the straight from its entry state: odeint (LSODA) on the stations, or solve_ivp
    (``o["method"]``) with its steps added to them. Returns (stations, Y (m + 1, n), ok, message)."""
    y0 = np.concatenate(([0.0], u0))
    atol = np.concatenate(([1e-6 * max(1.0, 1e-6 * P0)], np.full(m, 1e-7)))
    sl = _straight_stations(L, o["ds"], D)
    if o["method"] == "odeint":
        hmax = 0.0 if not np.isfinite(o["max_step"]) else float(o["max_step"])
        with _WARNINGS_LOCK, warnings.catch_warnings():  # catch_warnings is not thread-safe
            warnings.simplefilter("ignore", ODEintWarning)
            Y, info = odeint(rhs, y0, sl, rtol=o["rtol"], atol=atol, hmax=hmax, tfirst=True,
                             full_output=True, mxstep=20000)
        Y = Y.T
        ok = info["message"].startswith("Integration successful")
        msg = info["message"]
    else:
        sol = solve_ivp(rhs, (0.0, L), y0, method=o["method"], rtol=o["rtol"], atol=atol,
                        max_step=o["max_step"], dense_output=True)
        ok, msg = sol.success, sol.message
        sl = np.union1d(sl, sol.t)
        keep = np.concatenate(([True], np.diff(sl) > 1e-9 * L))
        sl = sl[keep]
        sl[-1] = L
        Y = sol.sol(sl)
    return sl, Y, ok, msg


def _straight_stations(L: float, ds: float, D: float) -> np.ndarray:
    """Stations of a straight: uniform every ds plus a geometric cluster at the segment start (acceleration zone)."""
    n = max(2, int(math.ceil(L / ds)) + 1)
    near = D * 2.0 ** np.arange(-2, 40)
    near = near[near < min(ds, L)]
    return np.union1d(np.linspace(0.0, L, n), near)


def _check_straight_solution(P0: float, Y: np.ndarray, sl: np.ndarray, ok: bool, msg, sin_t: float, c: dict) -> None:
    """Checks on the accepted solution of a straight: pressure left and below the sonic limit, dilute
    phase, the solver's success, no carried class stalling (FlowError, _OutOfPressure)."""
    RT, Gg, rho_p, d = float(c["RT"]), float(c["Gg"]), float(c["rho_p"]), c["d"]
    m = len(d)
    P_min = 1e-3 * P0
    Pn = P0 - Y[0]
    rho_n = np.maximum(Pn, P_min) / RT
    alpha_n = (np.asarray(c["Gi"])[:, None] / (rho_p * np.maximum(Y[1:], U_STALL_MPS))).sum(axis=0) if m else 0.0 * Pn
    eps_n = 1.0 - alpha_n
    v_n = Gg / (rho_n * np.maximum(eps_n, 0.05))
    bad = (Pn <= 0.02 * P0) | (eps_n - Gg * v_n / np.maximum(Pn, P_min) < 0.02)
    if np.any(bad):
        j = int(np.argmax(bad))
        raise _OutOfPressure(
            f"the line runs out of pressure {sl[j]:.1f} m into segment {c['seg']} (the gas would pass the isothermal "
            f"sonic velocity sqrt(R T) = {math.sqrt(RT):.0f} m/s or the pressure would fall below zero): raise the inlet "
            "pressure, lower the gas velocity or the solids flow, or use a wider or shorter pipe")
    if m and np.max(alpha_n) > 0.3:
        j = int(np.argmax(alpha_n))
        raise FlowError(f"solids volume fraction {alpha_n[j]:.2f} at {sl[j]:.2f} m into segment {c['seg']}: not dilute phase; "
                        "raise the gas velocity or lower the solids flow")
    if not ok:
        raise FlowError(f"the flow solver failed in segment {c['seg']}: {msg}")
    carried = np.asarray(c["Gi"]) > 0  # classes without mass are probes: they may stall
    if m and np.any(carried) and np.min(Y[1:][carried]) < 2.0 * U_STALL_MPS:
        Yc = np.where(carried[:, None], Y[1:], np.inf)
        j = int(np.argmax(np.min(Yc, axis=0) < 2.0 * U_STALL_MPS))
        k = int(np.argmin(Yc[:, j]))
        raise FlowError(
            f"particles of {d[k] * 1e3:.3g} mm stall {sl[j]:.2f} m into segment {c['seg']} "
            f"(inclination {math.degrees(math.asin(max(-1, min(1, sin_t)))):.0f} deg): the gas cannot carry them; "
            "raise the gas velocity or lower the solids flow")


def gas_only_pressure_drop_Pa(layout: Layout, **kwargs) -> float:
    """Pressure drop of the line with the gas alone (solids mass flow 0, same gas settings)."""
    lay = replace(layout, solids=Solids(0.0, layout.solids.psd))
    return solve_flow(lay, None, d_class_m=np.empty(0), **kwargs).pressure_drop_Pa
