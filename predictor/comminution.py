"""Comminution functions: whether a particle breaks in an impact, how it weakens, what it breaks into.

Two families behind one interface (:class:`ComminutionModel`, built by :func:`comminution_model`
from a :class:`~predictor.material.Material`):

- ``kalman`` (force based, Kalman group): log-logistic strength distribution, an equivalence
  function turning the impact velocity into a compression force (Hertz or power law) and a
  force-space fatigue law. Per-particle state: current strength ``F_b``.
- ``vogel_peukert`` (energy based, Vogel & Peukert 2003 as coded in LIGGGHTS-PFM): breakage
  probability from the accumulated mass-specific excess impact energy, compared with a
  breakability drawn once per particle. Per-particle state: breakability ``U`` and the
  accumulated excess energy.

Both share the t10-tn fragment function (:func:`fragment_split`). Equations and tags are in
``../shared/reference/model_reference.md`` section 2; every physics function below names its
equation and source in its first docstring line. All functions are vectorised over particles.

State layout: a float array of shape (n, 2). kalman: ``[:, 0]`` = strength F_b (N), ``[:, 1]``
unused (0). vogel_peukert: ``[:, 0]`` = breakability U in (0, 1), ``[:, 1]`` = accumulated excess
specific energy sum_k max(0, W_k - xWmin/d) (J/kg).

Wall impacts are flagged by a NaN partner diameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .material import BreakageFunction, KalmanParams, Material, VogelPeukertParams

# keep the largest (residual) fragment at least this fraction of the parent volume, so its
# size stays positive even when t_n for the coarsest n is close to 1
_MIN_RESIDUAL_VOLUME_FRACTION = 1e-6


# --------------------------------------------------------------------------- Hertz contact
def sphere_mass_kg(d_m, rho_kgpm3):
    """Sphere mass m = rho pi d^3 / 6."""
    d = np.asarray(d_m, dtype=float)
    return rho_kgpm3 * math.pi * d ** 3 / 6.0


def hertz_effective_modulus_Pa(E1_Pa, nu1, E2_Pa, nu2):
    """Hertz effective modulus 1/E* = (1-nu1^2)/E1 + (1-nu2^2)/E2 (Johnson, Contact Mechanics, 1985, eq. 4.22; model_reference 2.3)."""
    return 1.0 / ((1.0 - np.asarray(nu1) ** 2) / np.asarray(E1_Pa, dtype=float)
                  + (1.0 - np.asarray(nu2) ** 2) / np.asarray(E2_Pa, dtype=float))


def hertz_effective_radius_m(r1_m, r2_m=None):
    """Hertz effective radius R* = R1 R2/(R1+R2); R* = R1 for a wall (r2 None, inf or NaN) (model_reference 2.3)."""
    r1 = np.asarray(r1_m, dtype=float)
    if r2_m is None:
        return r1.copy()
    r2 = np.asarray(r2_m, dtype=float)
    wall = ~np.isfinite(r2)
    r2s = np.where(wall, 1.0, r2)
    return np.where(wall, r1, r1 * r2s / (r1 + r2s))


def hertz_effective_mass_kg(m1_kg, m2_kg=None):
    """Reduced mass m* = m1 m2/(m1+m2); m* = m1 for a wall (m2 None, inf or NaN) (model_reference 2.3)."""
    m1 = np.asarray(m1_kg, dtype=float)
    if m2_kg is None:
        return m1.copy()
    m2 = np.asarray(m2_kg, dtype=float)
    wall = ~np.isfinite(m2)
    m2s = np.where(wall, 1.0, m2)
    return np.where(wall, m1, m1 * m2s / (m1 + m2s))


def hertz_max_overlap_m(m_eff_kg, v_n_mps, E_eff_Pa, R_eff_m):
    """Hertz maximum overlap delta_max = [15 m* v^2 / (16 E* R*^0.5)]^0.4 (Johnson 1985, sec. 11.4; model_reference 2.3)."""
    v = np.asarray(v_n_mps, dtype=float)
    return (15.0 * np.asarray(m_eff_kg) * v ** 2 / (16.0 * np.asarray(E_eff_Pa) * np.sqrt(R_eff_m))) ** 0.4


def hertz_max_force_N(m_eff_kg, v_n_mps, E_eff_Pa, R_eff_m):
    """Hertz maximum contact force F_max = (4/3) E* R*^0.5 delta_max^1.5 (Johnson 1985, sec. 11.4; model_reference 2.3)."""
    dmax = hertz_max_overlap_m(m_eff_kg, v_n_mps, E_eff_Pa, R_eff_m)
    return 4.0 / 3.0 * np.asarray(E_eff_Pa) * np.sqrt(R_eff_m) * dmax ** 1.5


def equivalent_force_hertz_N(F_max_N, prefactor):
    """Equivalence function, Hertz form F_eq = c F_max,Hertz (model_reference 2.3 [S]: c absorbs plasticity and flaws)."""
    return prefactor * np.asarray(F_max_N, dtype=float)


def equivalent_force_power_law_N(v_n_mps, d_m, a_N, b, k, d_ref_m):
    """Equivalence function, power-law form F_eq = a v^b (d/d_ref)^k (Rozenblat et al. 2013 form, model_reference 2.3 [R])."""
    v = np.maximum(np.asarray(v_n_mps, dtype=float), 0.0)
    return a_N * v ** b * (np.asarray(d_m, dtype=float) / d_ref_m) ** k


# --------------------------------------------------------------------------- strength
def strength_F50_N(d_m, F50_ref_N, d_ref_m, size_exponent):
    """Median crushing force F50(d) = F50_ref (d/d_ref)^n (model_reference 2.1 [R])."""
    return F50_ref_N * (np.asarray(d_m, dtype=float) / d_ref_m) ** size_exponent


def loglogistic_breakage_probability(F_N, F50_N, shape, F_min_N=0.0):
    """Log-logistic strength distribution with a threshold, P_b(F) = 1/(1+((F50-F_min)/(F-F_min))^m) for F > F_min, else 0 (Rozenblat et al. 2011 form, model_reference 2.1 [R]; threshold shift ours, docs/formats.md section 2)."""
    F = np.asarray(F_N, dtype=float) - np.asarray(F_min_N, dtype=float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        ratio = np.where(F > 0.0, (np.asarray(F50_N) - F_min_N) / np.where(F > 0.0, F, 1.0), np.inf)
        return np.where(F > 0.0, 1.0 / (1.0 + ratio ** shape), 0.0)


def loglogistic_strength_quantile_N(u, F50_N, shape, F_min_N=0.0):
    """Inverse CDF of the thresholded log-logistic strength: F = F_min + (F50-F_min) (u/(1-u))^(1/m), u in (0,1) (inverts the above)."""
    u = np.asarray(u, dtype=float)
    return F_min_N + (np.asarray(F50_N) - F_min_N) * (u / (1.0 - u)) ** (1.0 / shape)


def fatigue_strength_N(F_b_N, F_eq_N, coefficient, exponent):
    """Force-space fatigue after a sub-critical impact F_b <- F_b [1 - c_f (F_eq/F_b)^alpha] (model_reference 2.4 [S])."""
    Fb = np.asarray(F_b_N, dtype=float)
    ratio = np.clip(np.asarray(F_eq_N, dtype=float) / Fb, 0.0, 1.0)
    return Fb * np.maximum(1.0 - coefficient * ratio ** exponent, 0.0)


# --------------------------------------------------------------------------- Vogel-Peukert
def vp_specific_excess_energy_Jpkg(W_Jpkg, d_m, x_w_min_Jm_per_kg):
    """Excess mass-specific impact energy max(0, W - xWmin/d) of one impact (Vogel & Peukert 2003; LIGGGHTS-PFM fix_break_particle, model_reference 2.4/2.5 [C])."""
    return np.maximum(np.asarray(W_Jpkg, dtype=float) - x_w_min_Jm_per_kg / np.asarray(d_m, dtype=float), 0.0)


def vp_breakage_probability(d_m, excess_sum_Jpkg, f_mat_kg_per_Jm):
    """Vogel-Peukert breakage probability S = 1 - exp(-f_mat d sum_k max(0, W_k - xWmin/d)) (Vogel & Peukert 2003, model_reference 2.4 [C])."""
    return -np.expm1(-f_mat_kg_per_Jm * np.asarray(d_m, dtype=float) * np.asarray(excess_sum_Jpkg, dtype=float))


# --------------------------------------------------------------------------- t10-tn
def t10_from_probability(P, t10_max):
    """Breakage index t10 = t10_max P (LIGGGHTS-PFM particleSizeDistribution, model_reference 2.2 [C])."""
    return t10_max * np.clip(np.asarray(P, dtype=float), 0.0, 1.0)


def tn_from_t10(t10, n):
    """Cumulative mass fraction passing d_parent/n: t_n = 1 - (1 - t10)^(9/(n-1)) (LIGGGHTS-PFM, model_reference 2.2 [C])."""
    t10 = np.asarray(t10, dtype=float)
    n = np.asarray(n, dtype=float)
    return -np.expm1(9.0 / (n - 1.0) * np.log1p(-np.minimum(t10, 1.0 - 1e-15)))


def tn_size_fraction(T, t10):
    """Relative size x = d/d_parent at which the t_n curve passes the mass fraction T (inverse of
    :func:`tn_from_t10` in the size ratio x = 1/n): x = ln(1-T) / (ln(1-T) + 9 ln(1-t10)), 0 at T = 0,
    1 at T = 1 (and 1 where t10 = 0, whose bands are empty)."""
    a = np.log1p(-np.minimum(np.asarray(T, dtype=float), 1.0 - 1e-16))
    c = 9.0 * np.log1p(-np.minimum(np.asarray(t10, dtype=float), 1.0 - 1e-15))
    den = a + c
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den < 0.0, a / np.where(den < 0.0, den, -1.0), 1.0)


@dataclass
class Fragments:
    """Fragments of a batch of breakage events (one entry per fragment *kind*).

    ``multiplicity[j]`` identical fragments of diameter ``d_m[j]``, each holding the fraction
    ``mass_fraction[j]`` of the mass of parent ``parent_index[j]``. Per parent,
    sum(multiplicity * mass_fraction) == 1 to machine precision (the residual fragment takes
    ``1 - sum(others)``). ``band[j]``: index j of the t_n band the kind was drawn in (its size lies
    between d_parent/n_{j+1} (the floor for the last band) and d_parent/n_j), -1 for the residual.
    """

    parent_index: np.ndarray  # int64
    d_m: np.ndarray
    multiplicity: np.ndarray  # float64 (integer valued)
    mass_fraction: np.ndarray
    is_residual: np.ndarray  # bool: the largest, 'left-over' fragment of each parent
    band: np.ndarray | None = None  # int64: t_n band of the kind, -1 for the residual


# kinds per t_n band (sub-bands of equal mass), at most: caps the entities a breakage makes
FRAGMENT_KINDS_PER_BAND = 4
_VOL_GRID = 2.0 ** 53


def fragment_split(rng: np.random.Generator, d_parent_m, t10, tn_family, d_floor_m=None,
                   kinds_per_band: int = FRAGMENT_KINDS_PER_BAND) -> Fragments:
    """t10-tn fragment function with sizes sampled inside the t_n bands and exact mass balance
    (LIGGGHTS-PFM radii() idea, model_reference 2.2 [C]; sampling and rounding rules ours).

    For each parent and each n_j of the family (ascending), band j between d/n_{j+1} and d/n_j
    holds t_{n_j} - t_{n_{j+1}} of the parent mass; the last band, everything below d/n_k, holds
    t_{n_k} and reaches down to the floor ``d_floor_m`` (the smallest fragment tracked: the
    material's ``min_fragment_d_m``; None: d/n_k^2 n_{k-1}, one more step of the family). The mass
    above d/n_1 (1 - t_{n_1}) is the residual fragment's.

    Inside a band the sizes follow the t_n curve's own mass density, t(x) = 1 - (1-t10)^(9 (x/(1-x)))
    at x = d_frag/d (the same law as between the t_n points, :func:`tn_size_fraction`); the last
    band's density is that of the curve between the floor and d/n_k, renormalised to t_{n_k} (the
    curve's mass below the floor is spread over the band, not lost). A band is cut into
    S = min(ceil(band mass x n_j^3), ``kinds_per_band``) sub-bands of equal mass (stratified in
    the t_n curve; S is at least the number of top-size fragments it holds, so coarse bands with few
    fragments get one kind per fragment), and each sub-band is one fragment *kind*: a size drawn
    from the density inside the sub-band, x^3 the volume fraction of one fragment, and the number
    c = sub-band mass / x^3 rounded stochastically (floor + Bernoulli(frac)). Given the drawn size
    the expected mass of a kind is its sub-band's mass exactly, so the expected mass in every band
    (and below every size, within the band as well) is that of the t_n curve. Kinds are taken coarse
    to fine, and one is rounded down when rounding up would leave the residual fragment less than
    1e-6 of the parent volume. The residual fragment gets the volume parent minus the sum of all
    others, so mass is conserved exactly (the fractions lie on a 2^-53 grid: their sums are exact).
    Deterministic for a given ``rng`` state.

    The cap biases the finest bands when 1 - t_{n_1} is small against the rounding noise of the
    coarse fragments (t10 above about 0.25 with the default family): measured on 40,000 parents,
    at t10 = 0.3 the last band holds 5 % less than t_{n_k} (0.7 % less in the one before) and the
    residual 0.043 against 1 - t_2 = 0.040; at t10 = 0.4, 10 % less in the last band and a residual
    of 0.016 against 0.010 (top-size filling, the former rule: 32 % and 36 % less, residuals 0.054
    and 0.032). Up to t10 = 0.2 the band masses agree with t_n within 0.1 %. Taking the kinds fine
    to coarse instead moves the bias to the coarsest band, with a larger residual error (0.031 at
    t10 = 0.4).
    """
    d = np.atleast_1d(np.asarray(d_parent_m, dtype=float))
    t10 = np.broadcast_to(np.asarray(t10, dtype=float), d.shape)
    ns = np.asarray(tn_family, dtype=float)
    S_max = max(int(kinds_per_band), 1)
    bands = _tn_bands(d, t10, ns, d_floor_m)
    x, vol_each, counts = _fragment_kinds(rng, t10, ns, S_max, *bands)
    return _fragments_of(d, x, vol_each, counts, ns.size, S_max)


def _tn_bands(d, t10, ns, d_floor_m):
    """The t_n bands of each parent (fragment_split): band masses (npar, k), their edges x_lo, x_hi
    in x = d_frag/d, and the t_n curve at those edges, T_lo and T_hi (the last band's lower edge at
    the floor)."""
    npar, k = d.size, ns.size
    tn = tn_from_t10(t10[:, None], ns[None, :])  # (npar, k): mass passing d/n_j
    nxt = np.concatenate([tn[:, 1:], np.zeros((npar, 1))], axis=1)
    band = np.maximum(tn - nxt, 0.0)                               # band masses
    x_hi = np.broadcast_to(1.0 / ns, (npar, k))                    # band edges in x = d_frag/d
    if d_floor_m is None:
        x_floor = np.full(npar, ns[-2] / ns[-1] ** 2 if k > 1 else 0.5 / ns[-1])
    else:
        x_floor = np.asarray(d_floor_m, dtype=float) / d
    x_lo = np.concatenate([np.broadcast_to(1.0 / ns[1:], (npar, k - 1)),
                           np.clip(x_floor, 0.0, 1.0 / ns[-1])[:, None]], axis=1)
    # the t_n curve at the band edges (the lower one of the last band: at the floor)
    T_hi = tn
    T_lo = np.concatenate([tn[:, 1:], tn_from_t10(t10[:, None], 1.0 / np.maximum(x_lo[:, -1:], 1e-300))],
                          axis=1)
    return band, x_lo, x_hi, np.minimum(T_lo, T_hi), T_hi


def _fragment_kinds(rng, t10, ns, S_max, band, x_lo, x_hi, T_lo, T_hi):
    """The fragment kinds of each parent (fragment_split): sub-band sizes x, the volume fraction of
    one fragment on the 2^-53 grid and the stochastically rounded counts, coarse to fine, each
    (npar, k S_max); the residual keeps at least _MIN_RESIDUAL_VOLUME_FRACTION."""
    npar, k = band.shape
    S = np.clip(np.ceil(band * ns[None, :] ** 3), 1, S_max)        # kinds per band
    # sub-bands, coarse to fine inside each band: i = 0 is the top one
    i = np.arange(S_max)[None, None, :]
    used = i < S[:, :, None]
    u = rng.random((npar, k, S_max))
    q = (S[:, :, None] - i - u) / S[:, :, None]                    # fraction of the band's T range
    T = T_lo[:, :, None] + q * (T_hi - T_lo)[:, :, None]
    x = tn_size_fraction(T, t10[:, None, None])
    x = np.clip(x, x_lo[:, :, None], x_hi[:, :, None])              # inside the band edges, exactly
    # volume (mass) fraction of one fragment, on the grid of multiples of 2^-53 (a relative change
    # below 1e-6 for any fragment above 5e-6 of its parent): then every product count x fraction and
    # every partial sum up to 1 is exact in floating point, so a parent's fragments add up to 1
    # exactly, in any order
    vol_each = np.floor(x ** 3 * _VOL_GRID) / _VOL_GRID
    x = np.clip(np.cbrt(vol_each), x_lo[:, :, None], x_hi[:, :, None])
    kind_mass = np.where(used, band[:, :, None] / S[:, :, None], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        target = np.where(vol_each > 0.0, kind_mass / np.where(vol_each > 0.0, vol_each, 1.0), 0.0)
    base = np.floor(target)
    up = rng.random((npar, k, S_max)) < (target - base)
    cnt = (base + up).reshape(npar, k * S_max)
    vol_each = vol_each.reshape(npar, k * S_max)
    counts = np.empty_like(cnt)
    remaining = np.ones(npar)
    for j in range(k * S_max):  # coarse to fine (see fragment_split); k S_max is small
        allowed = np.floor(np.maximum(remaining - _MIN_RESIDUAL_VOLUME_FRACTION, 0.0) / vol_each[:, j])
        c = np.minimum(cnt[:, j], allowed)
        counts[:, j] = c
        remaining = remaining - c * vol_each[:, j]
    return x.reshape(npar, k * S_max), vol_each, counts


def _fragments_of(d, x, vol_each, counts, k: int, S_max: int) -> Fragments:
    """Fragments of every parent, ordered by parent: its residual first (parent minus the sum of the
    others, recomputed in one expression), then its kinds with at least one fragment."""
    npar = d.size
    residual = 1.0 - (counts * vol_each).sum(axis=1)
    pidx = np.repeat(np.arange(npar), k * S_max)
    d_frag = (d[:, None] * x).ravel()
    bidx = np.broadcast_to(np.repeat(np.arange(k), S_max), (npar, k * S_max)).ravel()
    mult = counts.ravel()
    frac = vol_each.ravel()
    keep = mult > 0
    out_p = np.concatenate([np.arange(npar), pidx[keep]])
    out_d = np.concatenate([d * np.cbrt(residual), d_frag[keep]])
    out_m = np.concatenate([np.ones(npar), mult[keep]])
    out_f = np.concatenate([residual, frac[keep]])
    out_r = np.concatenate([np.ones(npar, bool), np.zeros(int(keep.sum()), bool)])
    out_b = np.concatenate([np.full(npar, -1), bidx[keep]])
    order = np.argsort(out_p, kind="stable")
    return Fragments(out_p[order].astype(np.int64), out_d[order], out_m[order], out_f[order], out_r[order],
                     out_b[order].astype(np.int64))


# --------------------------------------------------------------------------- models
class ComminutionModel:
    """Interface: per-particle state, one impact, the fragments of broken particles."""

    name = "none"
    state_width = 2

    def __init__(self, material: Material):
        self.material = material
        self.breakage: BreakageFunction = material.comminution.breakage

    def initial_state(self, rng: np.random.Generator, d_m) -> np.ndarray:
        """Fresh (undamaged) state for particles of diameter d_m, shape (n, 2)."""
        return np.zeros((np.size(d_m), 2))

    def impact(self, rng: np.random.Generator, d_m, state, v_n_mps, partner_d_m=None):
        """Apply one impact to each particle. Returns (broke mask, new state, P) where P is the
        breakage probability of the event used by the fragment function."""
        n = np.size(d_m)
        return np.zeros(n, bool), np.array(state, dtype=float, copy=True), np.zeros(n)

    def fragments(self, rng: np.random.Generator, d_parent_m, P) -> Fragments:
        """Fragments of broken parents, t10 = t10_max P, down to the floor ``min_fragment_d_m``
        (see :func:`fragment_split`)."""
        b = self.breakage
        return fragment_split(rng, d_parent_m, t10_from_probability(P, b.t10_max), b.tn_family,
                              d_floor_m=b.min_fragment_d_m)


class KalmanModel(ComminutionModel):
    """Force-based chain: F_eq from the equivalence function, break if F_eq >= F_b, else fatigue."""

    name = "kalman"

    def __init__(self, material: Material):
        super().__init__(material)
        p: KalmanParams = material.comminution.kalman
        self.p = p
        w = material.wall
        self.E_pw = float(hertz_effective_modulus_Pa(material.youngs_modulus_Pa, material.poisson_ratio,
                                                     w.youngs_modulus_Pa, w.poisson_ratio))
        self.E_pp = float(hertz_effective_modulus_Pa(material.youngs_modulus_Pa, material.poisson_ratio,
                                                     material.youngs_modulus_Pa, material.poisson_ratio))

    def F50_N(self, d_m):
        p = self.p
        return strength_F50_N(d_m, p.strength_F50_N, p.strength_d_ref_m, p.strength_size_exponent)

    def F_min_N(self, d_m):
        """Threshold force F_min(d) = F_min,ref (d/d_ref)^n, with the size exponent of F50."""
        p = self.p
        return strength_F50_N(d_m, p.strength_threshold_N, p.strength_d_ref_m, p.strength_size_exponent)

    def initial_state(self, rng, d_m):
        d = np.atleast_1d(np.asarray(d_m, dtype=float))
        u = rng.random(d.shape)
        u = np.clip(u, 1e-300, 1.0 - 1e-16)
        st = np.zeros((d.size, 2))
        st[:, 0] = loglogistic_strength_quantile_N(u, self.F50_N(d), self.p.strength_shape, self.F_min_N(d))
        return st

    def hertz_force_N(self, d_m, v_n_mps, partner_d_m=None):
        """Maximum Hertz force of the impact; wall if partner diameter is None/NaN."""
        rho = self.material.density_kgpm3
        d = np.asarray(d_m, dtype=float)
        m = sphere_mass_kg(d, rho)
        if partner_d_m is None:
            return hertz_max_force_N(m, v_n_mps, self.E_pw, d / 2.0)
        pd = np.asarray(partner_d_m, dtype=float)
        wall = ~np.isfinite(pd)
        pds = np.where(wall, np.nan, pd)
        R = hertz_effective_radius_m(d / 2.0, pds / 2.0)
        M = hertz_effective_mass_kg(m, sphere_mass_kg(pds, rho))
        E = np.where(wall, self.E_pw, self.E_pp)
        return hertz_max_force_N(M, v_n_mps, E, R)

    def equivalent_force_N(self, d_m, v_n_mps, partner_d_m=None):
        """F_eq: hertz -> c F_max; power_law -> a v^b (d/d_ref)^k, scaled for a particle partner by
        the Hertz force ratio F_max(partner)/F_max(wall) at the same v (our assumption)."""
        p = self.p
        if p.equivalence == "hertz":
            return equivalent_force_hertz_N(self.hertz_force_N(d_m, v_n_mps, partner_d_m), p.equivalence_prefactor)
        F = equivalent_force_power_law_N(v_n_mps, d_m, p.equivalence_power_a_N, p.equivalence_power_b,
                                         p.equivalence_power_k, p.strength_d_ref_m)
        if partner_d_m is not None:
            ones = np.ones_like(np.asarray(d_m, dtype=float))
            ratio = self.hertz_force_N(d_m, ones, partner_d_m) / self.hertz_force_N(d_m, ones, None)
            F = F * ratio
        return F

    def impact(self, rng, d_m, state, v_n_mps, partner_d_m=None):
        p = self.p
        d = np.asarray(d_m, dtype=float)
        st = np.array(state, dtype=float, copy=True)
        F = self.equivalent_force_N(d, v_n_mps, partner_d_m)
        Fb = st[:, 0]
        broke = F >= Fb
        P = loglogistic_breakage_probability(F, self.F50_N(d), p.strength_shape, self.F_min_N(d))
        if p.fatigue_coefficient > 0.0:
            sub = ~broke
            st[sub, 0] = fatigue_strength_N(Fb[sub], F[sub], p.fatigue_coefficient, p.fatigue_exponent)
        return broke, st, P


class VogelPeukertModel(ComminutionModel):
    """Energy-based: accumulate max(0, W_k - xWmin/d), break when S >= U (U drawn once per particle).

    W_k is the mass-specific kinetic energy of the relative motion, W = (m*/m) v^2/2: v^2/2 for
    a wall impact, v^2/4 for two equal particles (our assumption for particle partners).
    """

    name = "vogel_peukert"

    def __init__(self, material: Material):
        super().__init__(material)
        self.p: VogelPeukertParams = material.comminution.vogel_peukert

    def initial_state(self, rng, d_m):
        d = np.atleast_1d(np.asarray(d_m, dtype=float))
        st = np.zeros((d.size, 2))
        st[:, 0] = 1.0 - rng.random(d.shape)  # U in (0, 1]: an impact-free particle never breaks
        return st

    def specific_energy_Jpkg(self, d_m, v_n_mps, partner_d_m=None):
        v = np.asarray(v_n_mps, dtype=float)
        W = 0.5 * v ** 2
        if partner_d_m is None:
            return W
        d = np.asarray(d_m, dtype=float)
        pd = np.asarray(partner_d_m, dtype=float)
        wall = ~np.isfinite(pd)
        r3 = np.where(wall, 0.0, (d / np.where(wall, 1.0, pd)) ** 3)  # m/m_partner
        return W / (1.0 + r3)  # m*/m = 1/(1 + m/m_partner)

    def impact(self, rng, d_m, state, v_n_mps, partner_d_m=None):
        p = self.p
        d = np.asarray(d_m, dtype=float)
        st = np.array(state, dtype=float, copy=True)
        W = self.specific_energy_Jpkg(d, v_n_mps, partner_d_m)
        st[:, 1] = st[:, 1] + vp_specific_excess_energy_Jpkg(W, d, p.x_w_min_Jm_per_kg)
        S = vp_breakage_probability(d, st[:, 1], p.f_mat_kg_per_Jm)
        broke = S >= st[:, 0]
        return broke, st, S


def comminution_model(material: Material) -> ComminutionModel:
    """The comminution model named by ``material.comminution.model``."""
    model = material.comminution.model
    if model == "kalman":
        return KalmanModel(material)
    if model == "vogel_peukert":
        return VogelPeukertModel(material)
    return ComminutionModel(material)
