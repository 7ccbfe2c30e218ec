"""Philox4x32-10 (kernels/common/rng.h): Random123 known-answer vectors, stream layout against a numpy
oracle, uniformity (chi^2) and independence of streams by seed / purpose / path / step."""
import numpy as np
import pytest

from pyrender_pmc.testing import oracles
from pyrender_pmc.testing.chi2 import SIGNIFICANCE, chi2_test, sidak_alpha
from pyrender_pmc.testing.probe import Probe as _ProbeBase

cl = pytest.importorskip("pyopencl")

N_STAT_TESTS = 5  # chi^2 tests in this file
ALPHA = sidak_alpha(SIGNIFICANCE, N_STAT_TESTS)
RNG_PURPOSE_TEST = 99

# Random123 kat_vectors, philox4x32 with 10 rounds: (counter, key, expected output)
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF, 0xFFFFFFFF), (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


class Probe(_ProbeBase):
    def stream(self, n, seed, purpose, path_base, step, n_calls=1):
        return self.run("rng_stream", n, (n * n_calls, 4), np.float32, np.uint32(seed), np.uint32(purpose),
                        np.uint64(path_base), np.uint32(step), np.int32(n_calls))


@pytest.fixture(scope="module")
def probe():
    from pyrender_pmc.device import get_context
    return Probe(get_context())


def test_philox_known_answers(probe):
    ctr = np.array([c for c, _, _ in KAT], dtype=np.uint32)
    key = np.array([k for _, k, _ in KAT], dtype=np.uint32)
    want = np.array([e for _, _, e in KAT], dtype=np.uint32)
    got = probe.run("philox_kat", len(KAT), (len(KAT), 4), np.uint32, probe.buf(ctr), probe.buf(key))
    for i in range(len(KAT)):
        assert np.array_equal(got[i], want[i]), f"vector {i}: {[hex(x) for x in got[i]]}"
    # and the numpy oracle used below agrees with Random123
    assert np.array_equal(oracles.philox4x32_10(ctr, key), want)


def test_stream_layout_matches_oracle(probe):
    """key = (seed, purpose), counter = (path lo, path hi, step, call index); 24-bit floats."""
    n, calls, seed, purpose, base, step = 64, 3, 12345, 7, (5 << 32) + 0xFFFFFFF0, 9
    got = probe.stream(n, seed, purpose, base, step, calls).reshape(n, calls, 4)
    path = base + np.arange(n, dtype=np.uint64)
    ctr = np.zeros((n, calls, 4), np.uint64)
    ctr[..., 0] = (path & np.uint64(0xFFFFFFFF))[:, None]
    ctr[..., 1] = (path >> np.uint64(32))[:, None]
    ctr[..., 2] = step
    ctr[..., 3] = np.arange(calls)[None, :]
    key = np.broadcast_to(np.array([seed, purpose], np.uint64), (n, calls, 2))
    bits = oracles.philox4x32_10(ctr, key)
    want = (bits >> 8).astype(np.float64) / 16777216.0
    assert np.array_equal(got.astype(np.float64), want)


def test_uniformity_chi2(probe):
    n = 250_000  # 1e6 floats
    u = probe.stream(n, 2024, RNG_PURPOSE_TEST, 0, 0)
    assert u.min() >= 0.0 and u.max() < 1.0
    flat = u.reshape(-1)
    bins = 1000
    obs = np.bincount(np.floor(flat * bins).astype(np.int64), minlength=bins)
    r = chi2_test(obs, np.full(bins, 1.0 / bins), flat.size, "rng_1d", ALPHA)
    assert r.passed, r.message
    # pairs of lanes (x, y) and (z, w): 2D uniformity / lane independence
    pairs = np.concatenate([u[:, :2], u[:, 2:]], axis=0)
    g = 64
    ij = np.floor(pairs * g).astype(np.int64)
    obs2 = np.bincount(ij[:, 0] * g + ij[:, 1], minlength=g * g)
    r = chi2_test(obs2, np.full(g * g, 1.0 / (g * g)), pairs.shape[0], "rng_2d_lanes", ALPHA)
    assert r.passed, r.message


def test_consecutive_calls_independent(probe):
    n = 125_000
    u = probe.stream(n, 77, RNG_PURPOSE_TEST, 1000, 3, n_calls=2).reshape(n, 2, 4)
    a, b = u[:, 0, 0], u[:, 1, 0]  # first lane of consecutive calls
    g = 32
    obs = np.bincount(np.floor(a * g).astype(np.int64) * g + np.floor(b * g).astype(np.int64), minlength=g * g)
    r = chi2_test(obs, np.full(g * g, 1.0 / (g * g)), n, "rng_consecutive", ALPHA)
    assert r.passed, r.message
    # neighbouring paths are independent too
    c = u[1:, 0, 0]
    d = u[:-1, 0, 0]
    obs = np.bincount(np.floor(c * g).astype(np.int64) * g + np.floor(d * g).astype(np.int64), minlength=g * g)
    r = chi2_test(obs, np.full(g * g, 1.0 / (g * g)), n - 1, "rng_neighbour_paths", ALPHA)
    assert r.passed, r.message


@pytest.mark.parametrize("change", ["seed", "purpose", "path", "step"])
def test_streams_differ(probe, change):
    n = 4096
    base = dict(seed=1, purpose=2, path_base=100, step=0)
    other = dict(base)
    other[{"path": "path_base"}.get(change, change)] += 1 if change != "path" else n  # disjoint paths
    a = probe.stream(n, **base).reshape(-1)
    b = probe.stream(n, **other).reshape(-1)
    assert np.mean(a == b) < 1e-3
    corr = np.corrcoef(a, b)[0, 1]
    assert abs(corr) < 5.0 / np.sqrt(a.size)  # ~5 sigma for independent uniforms
    # deterministic: the same parameters give the same numbers
    assert np.array_equal(a, probe.stream(n, **base).reshape(-1))
