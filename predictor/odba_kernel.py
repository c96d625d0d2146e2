"""The compiled engine of the ODBA Monte Carlo (numba): one chunk of a segment, particle by particle.

The same marching as the vectorised rounds of predictor.odba (``_numpy_round``), written per
particle: each tracked particle of the batch is followed through the chunk [s, b] until it
leaves it or breaks (broken ones go back to Python for the fragment function). Per event, as in
Uzi, Kalman and Levy's ODBA: the next event of the particle is the earliest of its wall clock,
its particle-particle clock and its next placed wall impact (bends and post-bend straights);
its position follows from the residence-time table; it draws an impact velocity from the
machine-function law of that kind, a partner size for a particle-particle impact, the next
waiting time of that kind, and the material function decides breakage (``impact``).

Built for throughput (issue #22):
- every particle draws from its own xoshiro256** stream (predictor.rng_streams), so the result
  is the same in any order and for any number of threads: a batch may be split into blocks run
  side by side (:func:`run_blocks`);
- the laws' gas-velocity factors (u/1 m/s)^exp_u and the local solids-fraction ratio are
  tabulated once per segment on the residence-time grid (:func:`law_table`): per event one cell
  lookup and a few linear interpolations instead of a pow per parameter;
- the per-event sums (impacts, velocity sums, events) go to one row per particle, summed in
  Python in a fixed order, never into shared accumulators.

The physics duplicates predictor.comminution and SegmentLaws in scalar form; tests check that
both agree.
"""
from __future__ import annotations

import math

import numpy as np

from .rng_streams import next_exponential, next_gamma, next_normal, next_u01, next_weibull

try:
    import numba as _numba

    _njit = _numba.njit(cache=True, nogil=True)
    # small helpers inlined into their callers at numba's IR level: a compiled call per event,
    # with its array arguments' reference counting, cost more than the helper itself
    _inline = _numba.njit(cache=True, nogil=True, inline="always")
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a dependency, the numpy engine stays usable
    HAVE_NUMBA = False

    def _njit(f):
        return f

    _inline = _njit

V_CODE = {"lognormal": 0, "weibull": 1, "gamma": 2}
W_CODE = {"exponential": 0, "weibull": 1, "gamma": 2}
MODEL_CODE = {"none": 0, "kalman_hertz": 1, "kalman_power_law": 2, "vogel_peukert": 3}
N_ACC = 5   # per-particle sums of a call: wall impacts, pp impacts, wall v sum, pp v sum, events
N_CACHE = 10  # per-particle law parameters (odba.SegmentLaws): 4 j + c of kind j, 8-9 the post-bend excess law
LT_ROWS = 11  # law table rows: 4 j + c: (u/1 m/s)^exp_u of parameter c of kind j; 8: alpha_s / alpha_ref;
#               9, 10: exp_u ln(u/1 m/s) of the velocity scale of kind 0, 1 (ln median of a lognormal)


def law_table(U_seg: np.ndarray, A_seg: np.ndarray, leu: np.ndarray, alpha_ref: float, ub: float | None) -> np.ndarray:
    """The (9, npts) law table of one segment on its residence-time grid: rows 4 j + c hold the gas
    velocity factor u^exp_u of law parameter c of kind j (j = 0 wall, 1 particle; u the local gas
    velocity, or a bend's inlet velocity ``ub`` throughout), row 8 the solids-fraction ratio
    alpha_s / alpha_ref that scales the particle-particle rate, rows 9 and 10 the logarithm of the
    velocity-scale factor of kind 0 and 1 (a lognormal's ln median = ln coefficient + row)."""
    u = np.full(U_seg.size, float(ub)) if ub is not None else np.asarray(U_seg, float)
    tab = np.empty((LT_ROWS, u.size))
    eus = np.asarray(leu, float).ravel()
    for r, eu in enumerate(eus):
        tab[r] = 1.0 if eu == 0.0 else (u if eu == 1.0 else u ** eu)
    tab[8] = np.asarray(A_seg, float) / alpha_ref
    with np.errstate(divide="ignore"):
        lu = np.log(u)
    tab[9] = 0.0 if eus[0] == 0.0 else eus[0] * lu
    tab[10] = 0.0 if eus[4] == 0.0 else eus[4] * lu
    return tab


@_inline
def _k_cell(x0, inv_dx, npts, x):
    """Cell i and weight f of x on the uniform grid from x0 (clamped): value = t[i] (1 - f) + t[i+1] f."""
    y = (x - x0) * inv_dx
    if not y > 0.0:  # also NaN
        y = 0.0
    i = int(y)
    if i > npts - 2:
        i = npts - 2
    f = y - i
    if f > 1.0:
        f = 1.0
    return i, f


@_inline
def _k_lerp(flat, fo, x0, inv_dx, npts, x):
    """Linear interpolation on a uniform grid (spacing 1/inv_dx from x0) stored from flat[fo], clamped at both ends."""
    i, f = _k_cell(x0, inv_dx, npts, x)
    return flat[fo + i] * (1.0 - f) + flat[fo + i + 1] * f


@_inline
def _k_par(c, LT, r, i, f):
    """Law parameter c u^exp_u at cell (i, f), from row r of the law table (floored at 1e-300)."""
    x = c * (LT[r, i] * (1.0 - f) + LT[r, i + 1] * f)
    return x if x > 1e-300 else 1e-300


@_inline
def _k_velocity(fam, lp0, p0, p1, s0, s1, s2, s3):
    """Impact velocity v and ln v of a law family (0 lognormal: ln v = ln median + sigma Z, with
    lp0 = ln median and p1 = sigma; 1 Weibull scale p0, shape p1; 2 gamma shape p0, scale p1) and
    the new stream state."""
    if fam == 0:
        z, s0, s1, s2, s3 = next_normal(s0, s1, s2, s3)
        lv = lp0 + p1 * z
        return math.exp(lv), lv, s0, s1, s2, s3
    if fam == 1:
        w, s0, s1, s2, s3 = next_weibull(p1, s0, s1, s2, s3)
        v = p0 * w
    else:
        v, s0, s1, s2, s3 = next_gamma(p0, p1, s0, s1, s2, s3)
    return v, math.log(v) if v > 0.0 else -np.inf, s0, s1, s2, s3


@_inline
def _k_wait(fam, p0, p1, s0, s1, s2, s3):
    """Waiting time of a law family (0 exponential rate p0; 1 Weibull scale p0, shape p1; 2 gamma
    shape p0, scale p1) and the new stream state."""
    if fam == 0:
        e, s0, s1, s2, s3 = next_exponential(s0, s1, s2, s3)
        return e / p0, s0, s1, s2, s3
    if fam == 1:
        w, s0, s1, s2, s3 = next_weibull(p1, s0, s1, s2, s3)
        return p0 * w, s0, s1, s2, s3
    return next_gamma(p0, p1, s0, s1, s2, s3)


@_njit
def _k_hertz_K(rho, E, d, pd):
    """Hertz F_max = K v^1.2 with K = (4/3) E* R*^0.5 [15 m*/(16 E* R*^0.5)]^0.6 (same law as
    comminution.hertz_max_force_N, rearranged); pd NaN means the wall."""
    m = rho * math.pi * d ** 3 / 6.0
    if pd != pd:
        R = 0.5 * d
        M = m
    else:
        r1, r2 = 0.5 * d, 0.5 * pd
        R = r1 * r2 / (r1 + r2)
        m2 = rho * math.pi * pd ** 3 / 6.0
        M = m * m2 / (m + m2)
    sR = math.sqrt(R)
    return 4.0 / 3.0 * E * sR * (15.0 * M / (16.0 * E * sR)) ** 0.6


@_njit
def _k_consts(code, cp, d):
    """Per-particle constants: (ln of the wall force factor, F50(d)); the wall force factor is
    c_eq K_Hertz (F = c_eq K v^1.2) or the power law's a (d/d_ref)^k (F = a (d/d_ref)^k v^b)."""
    if code == 1:
        return math.log(cp[3] * _k_hertz_K(cp[0], cp[1], d, np.nan)), cp[8] * (d / cp[7]) ** cp[9]
    if code == 2:
        return math.log(cp[4] * (d / cp[7]) ** cp[6]), cp[8] * (d / cp[7]) ** cp[9]
    return 0.0, 0.0


@_njit
def _k_impact(code, cp, d, st0, st1, v, lv, pd, lK1, F50):
    """One impact at velocity v (lv = ln v, -inf for 0): (broke, new st0, new st1, P); P only where
    broke. cp: see odba._comminution_params; lK1, F50 from _k_consts. The force in log space,
    F = exp(ln K + b ln v): one exp where K v^b costs a pow."""
    if code == 0:
        return False, st0, st1, 0.0
    if code == 3:  # Vogel-Peukert
        W = 0.5 * v * v
        if pd == pd:
            W = W / (1.0 + (d / pd) ** 3)
        ex = W - cp[14] / d
        if ex > 0.0:
            st1 = st1 + ex
        S = -math.expm1(-cp[13] * d * st1)
        return S >= st0, st0, st1, S
    if code == 1:
        if pd != pd:
            F = math.exp(lK1 + 1.2 * lv)
        else:
            F = cp[3] * _k_hertz_K(cp[0], cp[2], d, pd) * math.exp(1.2 * lv)
    else:
        F = math.exp(lK1 + cp[5] * lv)
        if pd == pd:
            F = F * _k_hertz_K(cp[0], cp[2], d, pd) / _k_hertz_K(cp[0], cp[1], d, np.nan)
    if F >= st0:
        # thresholded log-logistic P_b (comminution.loglogistic_breakage_probability): 0 at or below
        # F_min(d) = F_min,ref (d/d_ref)^n, 1/(1+((F50-F_min)/(F-F_min))^m) above it
        Fmin = cp[15] * (d / cp[7]) ** cp[9] if cp[15] > 0.0 else 0.0
        P = 1.0 / (1.0 + ((F50 - Fmin) / (F - Fmin)) ** cp[10]) if F > Fmin else 0.0
        return True, st0, st1, P
    if cp[11] > 0.0:
        ratio = min(max(F / st0, 0.0), 1.0)
        rp = ratio * ratio if cp[12] == 2.0 else ratio ** cp[12]
        st0 = st0 * max(1.0 - cp[11] * rp, 0.0)
    return False, st0, st1, 0.0


@_inline
def _k_start(s, b, fo, Fflat, s0_k, ids, npts_k, LT, cache, i_p, wfw, wfp, init_w, init_p, tw, tp, s0, s1, s2, s3):
    """Chunk start of one particle: residence times at s and at the chunk end b, and fresh
    exponential clocks of the kinds asked for (the others keep running)."""
    tc = _k_lerp(Fflat, fo, s0_k, ids, npts_k, s)
    tb = _k_lerp(Fflat, fo, s0_k, ids, npts_k, b)
    i, f = _k_cell(s0_k, ids, npts_k, s)
    if init_w:
        w, s0, s1, s2, s3 = _k_wait(wfw, _k_par(cache[i_p, 2], LT, 2, i, f), _k_par(cache[i_p, 3], LT, 3, i, f),
                                    s0, s1, s2, s3)
        tw = tc + w
    if init_p:
        g = LT[8, i] * (1.0 - f) + LT[8, i + 1] * f
        w, s0, s1, s2, s3 = _k_wait(wfp, _k_par(cache[i_p, 6], LT, 6, i, f), _k_par(cache[i_p, 7], LT, 7, i, f),
                                    s0, s1, s2, s3)
        tp = tc + w / g if g > 0.0 else np.inf
    return tc, tb, tw, tp, s0, s1, s2, s3


@_inline
def _k_placed(s, s1_seg, b, wl, lam, tc, fo, Fflat, s0_k, ids, npts_k, s0, s1, s2, s3):
    """The next of a particle's wl placed wall impacts: the smallest of wl points with density
    ~ exp(-x/lam) on [s, s1_seg] (uniform for lam inf), x = s - lam ln(1 + q (exp(-(s1-s)/lam) - 1)),
    q = 1 - U^(1/wl). Returns (position, time: inf beyond the chunk end b, stream state)."""
    u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
    qq = -math.expm1(math.log(u) / wl)
    if lam < np.inf:
        sw = s - lam * math.log1p(qq * math.expm1(-(s1_seg - s) / lam))
    else:
        sw = s + (s1_seg - s) * qq
    t = np.inf
    if sw < b:
        t = max(_k_lerp(Fflat, fo, s0_k, ids, npts_k, sw), tc)
    return sw, t, s0, s1, s2, s3


@_inline
def _k_partner(pool_d, pool_c, pool_guide, u):
    """The partner's size: the first pool entry with cumulative weight above u x total (guide table, O(1))."""
    npool = pool_d.size
    x = u * pool_c[npool - 1]
    lo = pool_guide[min(int(u * pool_guide.size), pool_guide.size - 1)]
    while lo < npool - 1 and pool_c[lo] <= x:
        lo += 1
    return pool_d[lo]


@_njit
def k_chunk(idx, rs, s_arr, tc_arr, tb_arr, tw_arr, tp_arr, lw_arr, lp_arr, wl_arr, lam_arr, st_arr, cw_arr, cp_arr,
            d_arr, cnt_arr, row_arr, cache, Fflat, Sflat, total, off_k, s0_k, ds_k, npts_k, T0_k, DT_k,
            b, s1_seg, cpp, lfam, LT, pool_d, pool_c, pool_guide, code, cpar, breakage, out_broke, out_P, out_acc,
            do_init, init_w, init_p):
    """The particles idx through the chunk ending at b, each until it leaves the chunk (s = b) or
    breaks; row q of out_broke, out_P and out_acc belongs to particle i = idx[q]. Each particle
    touches only its own entries and stream. cpp: placed wall impacts (0 none, 1 drawn with the
    segment's wall law, 2 post-bend excess impacts with their own law in cache columns 8, 9). (One
    loop body: a compiled call per particle, with its ~30 array arguments, cost more than its ~5
    events per chunk.)"""
    for q in range(idx.size):
        i = idx[q]
        s, tc, tb, tw, tp = s_arr[i], tc_arr[i], tb_arr[i], tw_arr[i], tp_arr[i]
        lw, lp, wl, lam = lw_arr[i], lp_arr[i], wl_arr[i], lam_arr[i]
        st0, st1, cw, cpn, d, cnt = st_arr[i, 0], st_arr[i, 1], cw_arr[i], cp_arr[i], d_arr[i], cnt_arr[i]
        s0, s1, s2, s3 = rs[i, 0], rs[i, 1], rs[i, 2], rs[i, 3]
        row = row_arr[i]
        t0r = T0_k[row]
        idt = 1.0 / DT_k[row] if DT_k[row] > 0.0 else 0.0
        fo = row * total + off_k
        ids = 1.0 / ds_k
        vfw, wfw, vfp, wfp = lfam[0, 0], lfam[0, 1], lfam[1, 0], lfam[1, 1]
        lcw = math.log(max(cache[i, 0], 1e-300))   # ln of the velocity-scale coefficients (wall, pp)
        lcp = math.log(max(cache[i, 4], 1e-300))
        lcx = math.log(max(cache[i, 8], 1e-300))   # ... and of the post-bend excess impacts' law (cpp 2)
        iw = ip = vw = vp = ev = 0.0
        K1 = F50 = 0.0
        have_k = False  # the per-particle material constants: at its first impact in this call
        if do_init:
            tc, tb, tw, tp, s0, s1, s2, s3 = _k_start(s, b, fo, Fflat, s0_k, ids, npts_k, LT, cache, i, wfw, wfp,
                                                      init_w, init_p, tw, tp, s0, s1, s2, s3)
        while True:
            twe, sw, from_cpp = tw, np.inf, False   # twe: the earlier of the rate clock and the placed impact
            if cpp > 0 and wl > 0:
                sw, tcpp, s0, s1, s2, s3 = _k_placed(s, s1_seg, b, wl, lam, tc, fo, Fflat, s0_k, ids, npts_k,
                                                     s0, s1, s2, s3)
                if tcpp <= twe:
                    twe, from_cpp = tcpp, True
            te = min(twe, tp)
            if te >= tb:
                s, tc = b, tb
                break
            wall = twe <= tp
            se = sw if (from_cpp and wall) else _k_lerp(Sflat, fo, t0r, idt, npts_k, te)
            s = min(max(se, s), b)
            tc = te
            ic, f = _k_cell(s0_k, ids, npts_k, s)
            ev += 1.0
            pd = np.nan
            if wall and from_cpp and cpp == 2:   # a post-bend excess impact: its own law, at the entry
                v, lv, s0, s1, s2, s3 = _k_velocity(vfw, lcx, cache[i, 8], cache[i, 9], s0, s1, s2, s3)
            elif wall:
                v, lv, s0, s1, s2, s3 = _k_velocity(vfw, lcw + LT[9, ic] * (1.0 - f) + LT[9, ic + 1] * f,
                                                    _k_par(cache[i, 0], LT, 0, ic, f),
                                                    _k_par(cache[i, 1], LT, 1, ic, f), s0, s1, s2, s3)
            if wall:
                iw += cnt
                vw += cnt * v
                cw += 1.0
                lw = te
                if from_cpp:
                    wl -= 1
                else:
                    w, s0, s1, s2, s3 = _k_wait(wfw, _k_par(cache[i, 2], LT, 2, ic, f),
                                                _k_par(cache[i, 3], LT, 3, ic, f), s0, s1, s2, s3)
                    tw = te + w
            else:
                v, lv, s0, s1, s2, s3 = _k_velocity(vfp, lcp + LT[10, ic] * (1.0 - f) + LT[10, ic + 1] * f,
                                                    _k_par(cache[i, 4], LT, 4, ic, f),
                                                    _k_par(cache[i, 5], LT, 5, ic, f), s0, s1, s2, s3)
                u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
                pd = _k_partner(pool_d, pool_c, pool_guide, u)
                ip += cnt
                vp += cnt * v
                cpn += 1.0
                g = LT[8, ic] * (1.0 - f) + LT[8, ic + 1] * f
                w, s0, s1, s2, s3 = _k_wait(wfp, _k_par(cache[i, 6], LT, 6, ic, f), _k_par(cache[i, 7], LT, 7, ic, f),
                                            s0, s1, s2, s3)
                tp = te + w / g if g > 0.0 else np.inf
                lp = te
            if breakage:
                if not have_k:
                    K1, F50 = _k_consts(code, cpar, d)
                    have_k = True
                br, st0, st1, P = _k_impact(code, cpar, d, st0, st1, v, lv, pd, K1, F50)
                if br:
                    out_broke[q] = True
                    out_P[q] = P
                    break
        s_arr[i], tc_arr[i], tb_arr[i], tw_arr[i], tp_arr[i] = s, tc, tb, tw, tp
        lw_arr[i], lp_arr[i], wl_arr[i], st_arr[i, 0], st_arr[i, 1] = lw, lp, wl, st0, st1
        cw_arr[i], cp_arr[i] = cw, cpn
        rs[i, 0], rs[i, 1], rs[i, 2], rs[i, 3] = s0, s1, s2, s3
        out_acc[q, 0], out_acc[q, 1], out_acc[q, 2], out_acc[q, 3], out_acc[q, 4] = iw, ip, vw, vp, ev
