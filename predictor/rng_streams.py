"""Random streams of the compiled Monte Carlo: one xoshiro256** stream per particle.

Every tracked particle (feed particle or fragment) carries its own generator state, four
64-bit words, seeded from the run's seed and the particle's serial number (the order in which
the run created it). A particle's draws therefore depend on nothing but the seed and its own
history: the compiled engine may follow particles in any order and in any number of threads
and produce the same numbers (issue #22).

- Generator: xoshiro256** (Blackman and Vigna, "Scrambled linear pseudorandom number
  generators", ACM TOMS 47(4) 2021), period 2^256 - 1; a uniform in (0, 1) from its top 53 bits.
- Seeding: SplitMix64 (Steele, Lea and Flood, OOPSLA 2014), the seeding the xoshiro authors
  recommend; particle n of a run with key K takes the SplitMix64 outputs 4n+1 ... 4n+4 after
  K, so no two particles of a run share a state.
- Standard normal: the ziggurat of Marsaglia and Tsang (J. Stat. Softw. 5(8), 2000) with 256
  layers; no state kept between draws (the inverse CDF, AS 241, cost 4x more per draw).
- Exponential -ln U; Weibull (-ln U)^(1/k); gamma by Marsaglia and Tsang (ACM TOMS 26 (2000)
  363-372) with Stuart's boost U^(1/a) for shape a < 1.

The samplers take and return the state as four scalars (s0, s1, s2, s3) so the compiled
kernel keeps a particle's state in registers over its events.
"""
from __future__ import annotations

import math

import numpy as np

try:
    import numba as _numba

    _njit = _numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - numba is a dependency
    def _njit(f):
        return f

_U = np.uint64
_GOLDEN = _U(0x9E3779B97F4A7C15)
_M1 = _U(0xBF58476D1CE4E5B9)
_M2 = _U(0x94D049BB133111EB)
_INV_2_53 = 1.0 / 9007199254740992.0


@_njit
def splitmix64(x):
    """The SplitMix64 output function of state x (Steele et al. 2014): z = x; z = (z ^ z>>30) M1;
    z = (z ^ z>>27) M2; z ^ z>>31 (all mod 2^64)."""
    z = x
    z = (z ^ (z >> _U(30))) * _M1
    z = (z ^ (z >> _U(27))) * _M2
    return z ^ (z >> _U(31))


@_njit
def run_key(seed):
    """The key of a run's streams from its integer seed (>= 0): SplitMix64 of seed x golden + a domain constant."""
    return splitmix64(_U(seed) * _GOLDEN + _U(0x6A09E667F3BCC909))


@_njit
def seed_streams(state, first, count, key, serial0):
    """Seed rows first ... first+count-1 of ``state`` ((n, 4) uint64) for the particles of serial
    numbers serial0 ... serial0+count-1: word j of particle n is SplitMix64 output 4n+j+1 after key."""
    for q in range(count):
        base = key + _U(4) * _U(serial0 + q) * _GOLDEN
        for j in range(4):
            state[first + q, j] = splitmix64(base + _U(j + 1) * _GOLDEN)


@_njit
def _rotl(x, k):
    return (x << _U(k)) | (x >> _U(64 - k))




# Ziggurat of the standard normal (Marsaglia and Tsang, J. Stat. Softw. 5(8), 2000) with 256
# layers of equal area v under f(x) = exp(-x^2/2): x_1 = r, x_{i+1} = f^-1(f(x_i) + v/x_i), the base
# layer (with the tail beyond r) of width x_0 = v/f(r). r and v close the recursion at the top
# (x_255 (1 - f(x_255)) = v); numpy's ziggurat uses the same r.
_ZIG_N = 256
_ZIG_R = 3.654152885361009
_ZIG_V = 0.004928673233974658


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray]:
    x = np.empty(_ZIG_N + 1)
    x[0] = _ZIG_V / math.exp(-0.5 * _ZIG_R * _ZIG_R)
    x[1] = _ZIG_R
    for i in range(1, _ZIG_N - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(math.exp(-0.5 * x[i] * x[i]) + _ZIG_V / x[i]))
    x[_ZIG_N] = 0.0
    return x, np.exp(-0.5 * x * x)


_ZIG_X, _ZIG_F = _ziggurat_tables()


@_njit
def next_u64(s0, s1, s2, s3):
    """One xoshiro256** step: (64 random bits, new s0, s1, s2, s3)."""
    r = _rotl(s1 * _U(5), 7) * _U(9)
    t = s1 << _U(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return r, s0, s1, s2, s3


@_njit
def next_u01(s0, s1, s2, s3):
    """One xoshiro256** step: (uniform in (0, 1), new s0, s1, s2, s3). The uniform is
    (top 53 bits + 1/2) / 2^53: never 0 nor 1, so -ln U and ln(1 - U) are finite."""
    r, s0, s1, s2, s3 = next_u64(s0, s1, s2, s3)
    return (float(r >> _U(11)) + 0.5) * _INV_2_53, s0, s1, s2, s3


@_njit
def next_normal(s0, s1, s2, s3):
    """Standard normal by the ziggurat and the new state: layer i from the low 8 bits, a signed
    uniform from the top 53; accepted at once when inside layer i's rectangle under f (about 99 %
    of draws), else the wedge test against f or, in the base layer, Marsaglia's tail beyond r."""
    while True:
        r, s0, s1, s2, s3 = next_u64(s0, s1, s2, s3)
        i = int(r & _U(0xFF))
        u = 2.0 * ((float(r >> _U(11)) + 0.5) * _INV_2_53) - 1.0
        z = u * _ZIG_X[i]
        if abs(z) < _ZIG_X[i + 1]:
            return z, s0, s1, s2, s3
        if i == 0:   # the tail |z| > r: x = -ln(U1)/r accepted when -2 ln U2 > x^2
            while True:
                u1, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
                u2, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
                xt = -math.log(u1) / _ZIG_R
                if -2.0 * math.log(u2) > xt * xt:
                    return (_ZIG_R + xt) if u > 0.0 else -(_ZIG_R + xt), s0, s1, s2, s3
        u3, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
        if _ZIG_F[i] + u3 * (_ZIG_F[i + 1] - _ZIG_F[i]) < math.exp(-0.5 * z * z):
            return z, s0, s1, s2, s3


@_njit
def next_exponential(s0, s1, s2, s3):
    """Standard exponential -ln U and the new state."""
    u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
    return -math.log(u), s0, s1, s2, s3


@_njit
def next_weibull(shape, s0, s1, s2, s3):
    """Weibull of unit scale, (-ln U)^(1/shape), and the new state."""
    u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
    return math.exp(math.log(-math.log(u)) / shape), s0, s1, s2, s3


@_njit
def next_gamma(shape, scale, s0, s1, s2, s3):
    """Gamma(shape, scale) by Marsaglia and Tsang (2000): for a >= 1, d = a - 1/3, c = 1/sqrt(9 d),
    accept X = d (1 + c Z)^3 when ln U < Z^2/2 + d - d V + d ln V (V = (1 + c Z)^3 > 0); for a < 1,
    Gamma(a + 1) U^(1/a)."""
    a = shape
    boost = 1.0
    if a < 1.0:
        u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
        boost = math.exp(math.log(u) / a)
        a = a + 1.0
    d = a - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        z, s0, s1, s2, s3 = next_normal(s0, s1, s2, s3)
        v = 1.0 + c * z
        if v <= 0.0:
            continue
        v = v * v * v
        u, s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
        if math.log(u) < 0.5 * z * z + d - d * v + d * math.log(v):
            return d * v * boost * scale, s0, s1, s2, s3


@_njit
def fill(state, i, n, out, kind, shape=1.0):
    """n draws of particle i's stream into out[:n], advancing its state (tests and benches): kind 0
    uniforms, 1 standard normals, 2 Gamma(shape, 1)."""
    s0, s1, s2, s3 = state[i, 0], state[i, 1], state[i, 2], state[i, 3]
    for q in range(n):
        if kind == 0:
            out[q], s0, s1, s2, s3 = next_u01(s0, s1, s2, s3)
        elif kind == 1:
            out[q], s0, s1, s2, s3 = next_normal(s0, s1, s2, s3)
        else:
            out[q], s0, s1, s2, s3 = next_gamma(shape, 1.0, s0, s1, s2, s3)
    state[i, 0], state[i, 1], state[i, 2], state[i, 3] = s0, s1, s2, s3


def new_streams(seed: int, n: int, serial0: int = 0) -> np.ndarray:
    """The (n, 4) uint64 states of particles serial0 ... serial0+n-1 of a run with this seed."""
    state = np.zeros((n, 4), dtype=np.uint64)
    seed_streams(state, 0, n, np.uint64(run_key(int(seed))), int(serial0))
    return state
