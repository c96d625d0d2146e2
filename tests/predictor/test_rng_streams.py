"""The per-particle random streams of the compiled engine (predictor.rng_streams): the generator
against the published algorithm, and the statistics of its variates against their laws."""
import numpy as np
import pytest
from scipy import stats

from predictor import rng_streams as R

M64 = 2 ** 64 - 1


def _splitmix_reference(x: int) -> int:
    """SplitMix64's output function as published (Steele, Lea and Flood 2014), in Python integers."""
    z = x & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


def _xoshiro_reference(s: list[int], n: int) -> list[int]:
    """xoshiro256** (Blackman and Vigna 2021) as published, in Python integers."""
    def rotl(x, k):
        return ((x << k) | (x >> (64 - k))) & M64

    out = []
    for _ in range(n):
        out.append((rotl((s[1] * 5) & M64, 7) * 9) & M64)
        t = (s[1] << 17) & M64
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
    return out


def test_splitmix_seeding_is_the_published_function():
    key = int(R.run_key(7))
    assert key == _splitmix_reference(7 * 0x9E3779B97F4A7C15 + 0x6A09E667F3BCC909)
    st = R.new_streams(7, 3, serial0=5)
    for q in range(3):
        for j in range(4):
            assert int(st[q, j]) == _splitmix_reference(key + (4 * (5 + q) + j + 1) * 0x9E3779B97F4A7C15)


def test_uniforms_are_the_published_xoshiro256starstar_outputs():
    st = R.new_streams(3, 1)
    ref = _xoshiro_reference([int(x) for x in st[0]], 1000)
    out = np.empty(1000)
    R.fill(st, 0, 1000, out, 0)
    np.testing.assert_array_equal(out, [((r >> 11) + 0.5) / 2.0 ** 53 for r in ref])


def test_uniform_statistics_and_open_interval():
    st = R.new_streams(11, 2)
    u = np.empty(1_000_000)
    R.fill(st, 0, u.size, u, 0)
    assert 0.0 < u.min() and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 1e-3
    # serial correlation of consecutive draws: 0 within 5 standard errors (1/sqrt(n))
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 5 / np.sqrt(u.size)


def test_streams_of_different_particles_and_seeds_are_uncorrelated():
    n = 200_000
    draws = []
    for seed, i in ((0, 0), (0, 1), (1, 0)):
        st = R.new_streams(seed, 2)
        u = np.empty(n)
        R.fill(st, i, n, u, 0)
        draws.append(u)
    for a in range(3):
        for b in range(a + 1, 3):
            assert abs(np.corrcoef(draws[a], draws[b])[0, 1]) < 5 / np.sqrt(n)
    assert not np.array_equal(draws[0][:100], draws[1][:100])


def test_ziggurat_closes_and_normals_follow_the_law():
    # the top layer of the ziggurat has the area of every other layer (r and v close the recursion)
    assert R._ZIG_X[255] * (1.0 - R._ZIG_F[255]) == pytest.approx(R._ZIG_V, rel=1e-9)
    st = R.new_streams(5, 1)
    z = np.empty(2_000_000)
    R.fill(st, 0, z.size, z, 1)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    se = 1 / np.sqrt(z.size)
    assert abs(z.mean()) < 5 * se and abs(z.std() - 1.0) < 5 * se / np.sqrt(2)
    # the tail beyond r = 3.654 (its own sampler): 2 Phi(-r) of the draws, within 5 binomial sd
    p_tail = 2 * stats.norm.sf(R._ZIG_R)
    assert abs(np.mean(np.abs(z) > R._ZIG_R) - p_tail) < 5 * np.sqrt(p_tail / z.size)
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / z.size) and abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / z.size)


@pytest.mark.parametrize("shape", [0.4, 1.0, 3.5])
def test_gamma_variates_follow_the_law(shape):
    st = R.new_streams(9, 1)
    g = np.empty(500_000)
    R.fill(st, 0, g.size, g, 2, shape)
    assert stats.kstest(g, "gamma", args=(shape,)).pvalue > 1e-3
    assert g.mean() == pytest.approx(shape, abs=5 * np.sqrt(shape / g.size))
