"""Wall impacts in a bend from its geometry: a ballistic rebound chain along the outer wall.

Mm-sized particles in conveying pipes are ballistic (Stokes number tau_p u / D of 10-100): in a
bend they keep the straight path they entered with until they meet the outer wall, rebound,
and fly a chord to the next contact. Where the particle meets the wall, and at what angle, is
geometry (R/D, deflection, where in the cross-section it entered); what happens at each contact
is the particle-wall contact law (normal restitution, Coulomb friction, the wall roughness).
This module follows that chain for sampled entry states (after Huber & Sommerfeld 1998 for the
rebound with a rough wall, and the hard-sphere impact with friction of Crowe, Sommerfeld & Tsuji,
"Multiphase flows with droplets and particles", 1998, ch. 7) and returns the mixture of the one
energetic primary impact and the weaker secondary ones, per passage, with the exit speed and the
passage time.

Model (all lengths in the bend plane; the pipe's circular cross-section enters through the
out-of-plane offset z of each particle):

1. Entry. The particle centre is uniform over the disk of radius a' = D/2 - d/2 (the centre
   stays a radius away from the wall), at radial position r0 = R + x and offset z; its direction
   makes the angle psi with the pipe axis in the bend plane, psi ~ N(0, psi_rms) (the transverse
   motion the particle brings from the straight upstream).
2. Walls. At offset z the outer and inner walls are the circles R +- sqrt(a'^2 - z^2) (the
   torus cut at height z). The particle flies straight (drag and gravity neglected over a bend:
   the bend length pi R theta/180 is short against the relaxation length tau_p u at these Stokes
   numbers) until it meets one of them, or leaves the bend at the deflection theta.
3. Contact. The wall normal is tilted in the plane by gamma ~ N(0, roughness + K alpha) (the
   virtual-wall roughness of Sommerfeld & Huber 1999, with K the particle shape's share, alpha the
   incidence angle; tilts the particle would not approach are drawn again, the shadow effect; the
   DEM applies the same). The normal impact velocity is
   v_n = -v . n. A contact counts as an impact if v_n >= v_c (the censor threshold of the fit:
   lighter contacts are a particle pressed against the wall, not an impact). Rebound:
   v_n' = e v_n, v_t' = v_t - min(mu (1 + e) v_n, 2/7 v_t) (sliding, or rolling without slip for
   a sphere: Crowe et al. 1998 eq. 7.40-7.43).
4. Sliding. A contact below v_c on the outer wall starts sliding: the particle stays on the wall
   to the bend exit, pressed by m v^2 / R_o, and its speed decays as v exp(-mu delta_phi) (Coulomb
   friction on a curved wall, the classical bend result, e.g. Schuchart 1969's model in
   Muschelknautz & Krambrock 1969).

Outputs per passage: the number of impacts (v_n >= v_c), their normal velocities (the mixture),
and the exit speed over the entry speed. Nothing here is fitted: e, mu and the roughness are the
DEM's contact parameters (or a material-wall pair's measured ones), psi_rms comes from the straight
upstream. Pure functions; the random draws come from the generator passed in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_CONTACTS = 200        # per passage; the chain stops earlier (sliding or exit) in practice


@dataclass(frozen=True)
class WallContact:
    """Particle-wall contact law of the rebound chain.

    restitution: normal coefficient of restitution e (-); friction: Coulomb coefficient mu (-);
    roughness_deg: s.d. of the in-plane wall tilt at each contact (deg); roughness_relative: its
    share that grows with the incidence angle alpha (s.d. += roughness_relative x alpha; the
    particle shape's scatter, workflows/shape_roughness.py)."""

    restitution: float
    friction: float
    roughness_deg: float = 0.0
    roughness_relative: float = 0.0


@dataclass(frozen=True)
class BendPassages:
    """Result of :func:`bend_passages`: per passage, impacts and exit speed; all impacts pooled."""

    impacts_per_passage: np.ndarray   # (n,) number of impacts with v_n >= v_c
    vn_mps: np.ndarray                # (m,) normal velocity of every impact, m/s
    primary: np.ndarray               # (m,) True for the first impact of its passage
    exit_speed_ratio: np.ndarray      # (n,) exit over entry speed
    passage_time_s: np.ndarray | None = None   # (n,) time from the entry plane to the exit plane

    @property
    def mean_impacts(self) -> float:
        return float(np.mean(self.impacts_per_passage))

    @property
    def mean_vn_mps(self) -> float:
        return float(np.mean(self.vn_mps)) if self.vn_mps.size else 0.0


def _entry_states(rng, n, a_m, R_m, psi_rms_rad):
    """Entry positions (x, z uniform on the disk of radius a') and directions (two transverse
    angles, each N(0, psi_rms)) at the bend entry plane y = 0, flow along +y."""
    rad = a_m * np.sqrt(rng.random(n))
    ang = 2.0 * np.pi * rng.random(n)
    p = np.stack([R_m + rad * np.cos(ang), np.zeros(n), rad * np.sin(ang)], axis=1)
    psi = psi_rms_rad * rng.standard_normal((n, 2))
    u = np.stack([np.sin(psi[:, 0]), np.ones(n), np.sin(psi[:, 1])], axis=1)
    return p, u / np.linalg.norm(u, axis=1, keepdims=True)


def _tube(p, R_m, a_m):
    """Torus function f = (rho - R)^2 + z^2 - a'^2 (< 0 inside the tube the centre can reach)."""
    rho = np.hypot(p[..., 0], p[..., 1])
    return (rho - R_m) ** 2 + p[..., 2] ** 2 - a_m * a_m


def _next_contact(p, u, R_m, a_m, step_m, max_len_m, chunk: int = 12):
    """Distance along each ray to the tube wall (marching in steps of step_m, a chunk of steps at a
    time for the rays still inside, then bisection); inf if none within max_len_m."""
    n = p.shape[0]
    lo, hi = np.full(n, 1e-9 * step_m), np.full(n, np.inf)
    todo = np.arange(n)
    k0 = 0
    n_steps = int(np.ceil(max_len_m / step_m))
    while todo.size and k0 < n_steps:
        ts = (k0 + np.arange(1, chunk + 1)) * step_m
        f = _tube(p[todo, None, :] + ts[None, :, None] * u[todo, None, :], R_m, a_m)
        out = f > 0.0
        has = out.any(axis=1)
        k = np.argmax(out, axis=1)
        j = todo[has]
        hi[j] = ts[k[has]]
        lo[j] = np.where(k[has] > 0, ts[np.maximum(k[has] - 1, 0)], lo[j] if k0 == 0 else ts[0] - step_m)
        todo = todo[~has]
        k0 += chunk
    has = np.isfinite(hi)
    lo_b, hi_b = lo[has], hi[has]
    ph, uh = p[has], u[has]
    for _ in range(40):
        mid = 0.5 * (lo_b + hi_b)
        o = _tube(ph + mid[:, None] * uh, R_m, a_m) > 0.0
        hi_b, lo_b = np.where(o, mid, hi_b), np.where(o, lo_b, mid)
    t = np.full(n, np.inf)
    t[has] = hi_b
    return t


def _wall_normal(h, R_m, a_m):
    """Unit wall normal into the tube at wall points h."""
    rho = np.hypot(h[:, 0], h[:, 1])
    g = np.stack([(rho - R_m) * h[:, 0] / rho, (rho - R_m) * h[:, 1] / rho, h[:, 2]], axis=1)
    return -g / np.linalg.norm(g, axis=1, keepdims=True)


def _tilt(rng, n_vec, sigma_rad):
    """Normals tilted by two independent N(0, sigma) angles in the tangent plane (roughness);
    sigma_rad a scalar or one per normal."""
    sigma_rad = np.asarray(sigma_rad, float)
    if not np.any(sigma_rad > 0.0):
        return n_vec
    a = np.cross(n_vec, np.array([0.0, 0.0, 1.0]))
    a_norm = np.linalg.norm(a, axis=1, keepdims=True)
    a = np.where(a_norm > 1e-9, a / np.maximum(a_norm, 1e-300), np.array([1.0, 0.0, 0.0]))
    b = np.cross(n_vec, a)
    g = np.reshape(sigma_rad, (-1, 1)) * rng.standard_normal((n_vec.shape[0], 2))
    m = n_vec + np.tan(g[:, :1]) * a + np.tan(g[:, 1:]) * b
    return m / np.linalg.norm(m, axis=1, keepdims=True)


def _shadowed_tilt(rng, n_vec, u, sigma_rad, tries: int = 20):
    """Tilted normals (:func:`_tilt`) that the particle moving along ``u`` approaches: a tilt facing
    away from it (the wall element in the shadow of the roughness) is drawn again, up to ``tries``
    times, then the plain wall is kept (Sommerfeld & Huber 1999's shadow effect; the same rule as
    fix attrition/log, so the chain models the DEM's wall)."""
    sigma = np.broadcast_to(np.asarray(sigma_rad, float), (n_vec.shape[0],))
    nt = _tilt(rng, n_vec, sigma)
    for _ in range(tries - 1):
        away = np.sum(u * nt, axis=1) >= 0.0
        if not away.any():
            return nt
        nt[away] = _tilt(rng, n_vec[away], sigma[away])
    away = np.sum(u * nt, axis=1) >= 0.0
    nt[away] = n_vec[away]
    return nt


def _rebound(u, v, n_vec, contact: WallContact):
    """Hard-sphere rebound with friction (Crowe et al. 1998, eq. 7.40-7.43) from a wall of unit
    normal n (into the flow): new direction, speed, and normal impact velocity."""
    vel = u * v[:, None]
    vn = -np.sum(vel * n_vec, axis=1)                  # > 0 into the wall
    vt_vec = vel + vn[:, None] * n_vec
    vt = np.linalg.norm(vt_vec, axis=1)
    e, mu = contact.restitution, contact.friction
    vt2 = vt - np.minimum(mu * (1.0 + e) * vn, 2.0 / 7.0 * vt)
    scale = np.where(vt > 0.0, vt2 / np.maximum(vt, 1e-300), 0.0)
    vel2 = vt_vec * scale[:, None] + (e * vn)[:, None] * n_vec
    v2 = np.linalg.norm(vel2, axis=1)
    return vel2 / np.maximum(v2, 1e-300)[:, None], v2, vn


def bend_passages(rng: np.random.Generator, n: int, *, v_entry_mps, d_m: float, D_m: float,
                  radius_over_D: float, deflection_deg: float, contact: WallContact,
                  psi_rms_rad: float = 0.0, v_censor_mps: float = 0.0) -> BendPassages:
    """Follow ``n`` particles of size ``d_m`` entering a bend (pipe diameter ``D_m``, centre-line
    radius ``radius_over_D`` D, deflection ``deflection_deg``) at ``v_entry_mps`` (scalar or (n,))
    through the rebound chain of the module docstring, in the torus of the bend."""
    R, a = radius_over_D * D_m, max(0.5 * (D_m - d_m), 1e-3 * D_m)
    th = np.radians(deflection_deg)
    p, u = _entry_states(rng, n, a, R, psi_rms_rad)
    v0 = np.broadcast_to(np.asarray(v_entry_mps, float), (n,)).copy()
    v, count, v_exit, T = v0.copy(), np.zeros(n, np.int64), np.zeros(n), np.zeros(n)
    n_exit = np.array([-np.sin(th), np.cos(th), 0.0])   # normal of the exit plane phi = theta
    vn_all, prim_all = [], []
    live = np.arange(n)
    step = a / 8.0
    chord_max = 2.0 * np.sqrt((R + a) ** 2 - max(R - a, 0.0) ** 2) + 2.0 * a
    for _ in range(MAX_CONTACTS):
        if live.size == 0:
            break
        t = _next_contact(p[live], u[live], R, a, step, chord_max)
        h = p[live] + np.where(np.isfinite(t), t, 0.0)[:, None] * u[live]
        phi = np.arctan2(h[:, 1], h[:, 0])
        gone = ~np.isfinite(t) | (phi >= th) | (phi < -1e-9)
        v_exit[live[gone]] = v[live[gone]]
        T[live[gone]] += _flight_to_exit_m(p[live[gone]], u[live[gone]], n_exit) / v[live[gone]]
        T[live[~gone]] += t[~gone] / v[live[~gone]]
        live, h, phi = live[~gone], h[~gone], phi[~gone]
        nv = _wall_normal(h, R, a)
        alpha = np.arcsin(np.clip(-np.sum(u[live] * nv, axis=1), 0.0, 1.0))   # incidence angle to the wall
        nt = _shadowed_tilt(rng, nv, u[live], np.radians(contact.roughness_deg) + contact.roughness_relative * alpha)
        u2, v2, vn = _rebound(u[live], v[live], nt, contact)
        hit = vn >= v_censor_mps
        vn_all.append(vn[hit])
        prim_all.append((count[live] == 0)[hit])
        count[live] += hit
        # pressed onto a smooth wall: slides to the exit; a rough wall tilts every contact anew
        slide = ~hit & (contact.roughness_deg <= 0.0) & (contact.roughness_relative <= 0.0)
        v_exit[live[slide]] = v[live[slide]] * np.exp(-contact.friction * np.maximum(th - phi[slide], 0.0))
        T[live[slide]] += _slide_time_s(h[slide], v[live[slide]], np.maximum(th - phi[slide], 0.0), contact.friction)
        live, h = live[~slide], h[~slide]
        p[live], u[live], v[live] = h + 1e-9 * a * nt[~slide], u2[~slide], v2[~slide]
    v_exit[live] = v[live]
    return BendPassages(count, np.concatenate(vn_all) if vn_all else np.zeros(0),
                        np.concatenate(prim_all) if prim_all else np.zeros(0, bool), v_exit / v0, T)


def _flight_to_exit_m(p, u, n_exit):
    """Straight flight from p along u to the exit plane (n_exit . x = 0; 0 if moving away from it)."""
    un = u @ n_exit
    return np.where(un > 1e-12, np.clip(-(p @ n_exit) / np.maximum(un, 1e-12), 0.0, None), 0.0)


def _slide_time_s(h, v, dphi, mu):
    """Time to slide the rest dphi of the bend on the outer wall at radius |h_xy| with the speed
    falling as v exp(-mu phi): R_o (exp(mu dphi) - 1) / (mu v) (R_o dphi / v without friction)."""
    R_o = np.hypot(h[:, 0], h[:, 1])
    if mu <= 0.0:
        return R_o * dphi / v
    return R_o * np.expm1(mu * dphi) / (mu * v)


def transverse_angle_rms_rad(wall_rate_per_s, u_particle_mps, D_m: float, d_m: float) -> float:
    """Rms angle, per transverse direction, of the particle direction to the pipe axis in a
    developed straight, from its wall collision rate: a particle bouncing across a pipe meets
    the wall once per chord; the mean chord of a disk of radius a' = D/2 - d/2 under isotropic
    crossing is pi a' / 2 (Cauchy), so the transverse speed is v_perp ~ rate x pi a' / 2 and
    psi_rms ~ v_perp / u_p / sqrt(2)."""
    a = max(0.5 * D_m - 0.5 * d_m, 1e-6 * D_m)
    v_perp = float(wall_rate_per_s) * 0.5 * np.pi * a
    return float(np.arctan2(v_perp, float(u_particle_mps)) / np.sqrt(2.0))


def wall_censor_velocity_mps(d_m: float, rho_kgpm3: float, E_Pa: float, nu: float, E_wall_Pa: float,
                             nu_wall: float, accel_mps2: float, factor: float = 3.0) -> float:
    """Normal velocity below which a wall contact is a particle pressed onto the wall, not an
    impact: v_c = factor a t_c(v_c), with the Hertz duration t_c = 2.87 (m^2 / (R E*^2 v))^(1/5)
    (Johnson 1985, eq. 11.24), solved: v_c = (2.87 factor a)^(5/6) (m^2 / (R E*^2))^(1/6); a is the
    acceleration pressing it on (v^2 / R_bend in a bend). The same rule as the fit's censoring
    (fitting/censoring.py), so the model counts what the machine functions count."""
    E_eff = 1.0 / ((1.0 - nu ** 2) / E_Pa + (1.0 - nu_wall ** 2) / E_wall_Pa)
    m = rho_kgpm3 * np.pi * d_m ** 3 / 6.0
    return float((2.87 * factor * accel_mps2) ** (5.0 / 6.0) * (m ** 2 / (0.5 * d_m * E_eff ** 2)) ** (1.0 / 6.0))


@dataclass(frozen=True)
class BendImpactStats:
    """Per-passage statistics of one bend at one particle size (from :func:`bend_passages`)."""

    d_m: float
    impacts_per_passage: float
    vn_mean_mps: float
    vn_var_mps2: float
    primary_fraction: float       # share of the impacts that are first impacts
    exit_speed_ratio: float
    v_censor_mps: float
    # median time from the entry to the exit plane (the chain has no drag, so a few particles it
    # slows to a crawl make a tail the gas would carry away: the median, not the mean)
    passage_time_median_s: float = float("nan")


def bend_impact_stats(d_m: float, *, v_entry_mps: float, D_m: float, radius_over_D: float,
                      deflection_deg: float, contact: WallContact, psi_rms_rad: float,
                      material: dict, n: int = 4000, seed: int = 0) -> BendImpactStats:
    """Impacts per passage and the moments of their normal velocities for one bend and size.
    ``material``: density_kgpm3, youngs_modulus_Pa, poisson_ratio and wall.youngs_modulus_Pa,
    wall.poisson_ratio (for the censor velocity, at the pressing acceleration v_b^2 / R with v_b
    the mean of the entry speed and the sliding exit speed v exp(-mu theta)). Deterministic for a
    seed."""
    R = radius_over_D * D_m
    v_b = 0.5 * v_entry_mps * (1.0 + np.exp(-contact.friction * np.radians(deflection_deg)))
    wall = material.get("wall", {})
    v_c = wall_censor_velocity_mps(d_m, material["density_kgpm3"], material["youngs_modulus_Pa"],
                                   material.get("poisson_ratio", 0.25), wall.get("youngs_modulus_Pa", 2.0e11),
                                   wall.get("poisson_ratio", 0.3), max(v_b ** 2 / R, 9.81))
    res = bend_passages(np.random.default_rng(seed), n, v_entry_mps=v_entry_mps, d_m=d_m, D_m=D_m,
                        radius_over_D=radius_over_D, deflection_deg=deflection_deg, contact=contact,
                        psi_rms_rad=psi_rms_rad, v_censor_mps=v_c)
    vn = res.vn_mps
    return BendImpactStats(d_m, res.mean_impacts, float(vn.mean()) if vn.size else 0.0,
                           float(vn.var()) if vn.size > 1 else 0.0,
                           float(res.primary.mean()) if vn.size else 0.0, float(res.exit_speed_ratio.mean()), v_c,
                           float(np.median(res.passage_time_s)))
