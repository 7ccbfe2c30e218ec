"""Sampling routines of kernels/common/sampling.h: chi^2 tests of the cosine hemisphere, the uniform
triangle and the GGX visible-normal sampler; GGX terms and Fresnel against numpy oracles."""
import numpy as np
import pytest

from pyrender_pmc.testing import oracles
from pyrender_pmc.testing.chi2 import SIGNIFICANCE, SphereGrid, chi2_sphere, chi2_square, sidak_alpha
from pyrender_pmc.testing.probe import Probe as _ProbeBase, f4, as_f4_array  # noqa: F401

cl = pytest.importorskip("pyopencl")

N = 1_000_000
VNDF_CASES = [(0.1, 30.0), (0.3, 0.0), (0.3, 70.0), (0.7, 85.0)]  # (alpha, theta_o in degrees)
N_STAT_TESTS = 3 + len(VNDF_CASES)  # cosine, triangle, chi2 self-test, VNDF cases
ALPHA = sidak_alpha(SIGNIFICANCE, N_STAT_TESTS)


Probe = _ProbeBase


@pytest.fixture(scope="module")
def probe():
    from pyrender_pmc.device import get_context
    return Probe(get_context())


def test_cosine_hemisphere_chi2(probe):
    out = probe.run("cosine_samples", N, (N, 4), np.float32, np.uint32(11))
    w = out[:, :3].astype(np.float64)
    assert np.allclose(np.linalg.norm(w, axis=1), 1.0, atol=1e-5)
    assert np.all(w[:, 2] >= 0)
    np.testing.assert_allclose(out[:, 3], oracles.pdf_cosine_hemisphere(w), rtol=1e-5, atol=1e-6)
    r = chi2_sphere(w, N, oracles.pdf_cosine_hemisphere, "cosine_hemisphere", ALPHA)
    assert r.passed, r.message


def test_uniform_triangle_chi2(probe):
    b = probe.run("triangle_samples", N, (N, 2), np.float32, np.uint32(12)).astype(np.float64)
    assert np.all(b >= 0) and np.all(b.sum(axis=1) <= 1.0 + 1e-6)

    def exact(grid):  # density 2 on {b1 + b2 <= 1}; the diagonal halves the cells with i + j = n - 1
        n = grid.n
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        return np.where(i + j < n - 1, 2.0, np.where(i + j == n - 1, 1.0, 0.0)) / (n * n)

    r = chi2_square(b, N, cell_prob=exact, name="uniform_triangle", alpha=ALPHA, n=50)
    assert r.passed, r.message
    # the point is uniform on any triangle: mean of the barycentrics is (1/3, 1/3)
    assert np.allclose(b.mean(axis=0), 1.0 / 3.0, atol=5 * np.sqrt(1 / 18.0 / N))


@pytest.mark.parametrize("alpha,theta_deg", VNDF_CASES)
def test_ggx_vndf_chi2(probe, alpha, theta_deg):
    th = np.radians(theta_deg)
    wo = np.array([np.sin(th) * np.cos(0.4), np.sin(th) * np.sin(0.4), np.cos(th)])
    out = probe.run("vndf_samples", N, (N, 4), np.float32, np.uint32(13), f4(wo), np.float32(alpha))
    m = out[:, :3].astype(np.float64)
    assert np.all(m[:, 2] >= 0)
    assert np.allclose(np.linalg.norm(m, axis=1), 1.0, atol=1e-5)
    ref = oracles.ggx_pdf_vndf(wo, m, alpha)
    np.testing.assert_allclose(out[:, 3], ref, rtol=2e-4, atol=1e-5 * ref.max())
    r = chi2_sphere(m, N, lambda d: oracles.ggx_pdf_vndf(wo, d, alpha), f"ggx_vndf_a{alpha}_t{theta_deg}", ALPHA)
    assert r.passed, r.message


@pytest.mark.parametrize("alpha", [0.1, 0.3, 0.7])
def test_ggx_terms_match_oracle_and_normalise(probe, alpha):
    rng = np.random.default_rng(5)
    m = oracles.uniform_sphere(20000, rng)
    m[:, 2] = np.abs(m[:, 2])
    wo = oracles.normalize(np.array([0.3, -0.2, 0.6]))
    out = probe.run("ggx_terms", m.shape[0], (m.shape[0], 4), np.float32, probe.buf(as_f4_array(m)),
                    f4(wo), np.float32(alpha))
    np.testing.assert_allclose(out[:, 0], oracles.ggx_D(m, alpha), rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(out[:, 1], oracles.ggx_G1(m, alpha), rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(out[:, 3], oracles.ggx_pdf_vndf(wo, m, alpha), rtol=2e-4, atol=1e-6)
    # the device D is normalised: integral of D(m) cos(theta_m) dm = 1 and of D_wo(m) dm = 1
    grid = SphereGrid(200, 16, z_range=(0.0, 1.0))
    pts, w, _ = grid.nodes(8)
    res = probe.run("ggx_terms", pts.shape[0], (pts.shape[0], 4), np.float32, probe.buf(as_f4_array(pts)),
                    f4(wo), np.float32(alpha)).astype(np.float64)
    assert abs(np.sum(res[:, 0] * pts[:, 2] * w) - 1.0) < 2e-3
    assert abs(np.sum(res[:, 3] * w) - 1.0) < 2e-3


def test_fresnel_dielectric_matches_oracle(probe):
    cos_i = np.concatenate([np.linspace(-1, 1, 4001), [0.0, 1.0, -1.0]]).astype(np.float32)
    for eta in (1.5, 1.0 / 1.5, 1.33, 2.4, 1.0):
        out = probe.run("fresnel_probe", cos_i.size, (cos_i.size, 4), np.float32, probe.buf(cos_i),
                        np.float32(eta), f4([1, 1, 1]), f4([0, 0, 0]))
        ref = oracles.fresnel_dielectric(cos_i.astype(np.float64), eta)
        np.testing.assert_allclose(out[:, 3], ref, atol=2e-6, rtol=1e-4, err_msg=f"eta={eta}")
    # normal incidence ((eta - 1) / (eta + 1))^2, TIR beyond the critical angle, eta = 1: no reflection
    out = probe.run("fresnel_probe", 3, (3, 4), np.float32, probe.buf(np.array([1.0, -0.5, 0.3], np.float32)),
                    np.float32(1.5), f4([1, 1, 1]), f4([0, 0, 0]))
    assert abs(out[0, 3] - 0.04) < 1e-6
    assert out[1, 3] == 1.0  # from inside at 60 degrees: sin_t = 1.5 * 0.866 > 1


def test_fresnel_conductor_matches_oracle(probe):
    cos_i = np.concatenate([np.linspace(0, 1, 2001), -np.linspace(0, 1, 11)]).astype(np.float32)
    cases = [((0.2, 0.92, 1.1), (3.9, 2.45, 2.14)),   # gold-ish
             ((1.5, 1.5, 1.5), (0.0, 0.0, 0.0)),      # k = 0: a dielectric
             ((0.0, 0.0, 0.0), (1.0, 5.0, 100.0)),    # eta = 0: F = 1
             ((2.9, 2.9, 2.9), (3.0, 0.5, 10.0))]
    for eta, k in cases:
        out = probe.run("fresnel_probe", cos_i.size, (cos_i.size, 4), np.float32, probe.buf(cos_i),
                        np.float32(1.5), f4(eta), f4(k))
        ref = oracles.fresnel_conductor(cos_i.astype(np.float64), eta, k)
        np.testing.assert_allclose(out[:, :3], ref, atol=2e-6, rtol=1e-4, err_msg=f"eta={eta} k={k}")
        assert np.all((out[:, :3] >= 0) & (out[:, :3] <= 1))
    # with k = 0 the conductor formula reduces to the dielectric one
    out = probe.run("fresnel_probe", cos_i.size, (cos_i.size, 4), np.float32, probe.buf(np.abs(cos_i)),
                    np.float32(1.5), f4((1.5, 1.5, 1.5)), f4((0, 0, 0)))
    np.testing.assert_allclose(out[:, 0], out[:, 3], atol=2e-6)


def test_chi2_helper_rejects_wrong_distributions():
    """The helper itself: a correct sampler passes, a wrong one, a pdf integrating to > 1, a negative
    pdf and samples in zero-pdf cells are all reported (numpy samples, no device needed)."""
    rng = np.random.default_rng(21)
    n = 200_000
    u = rng.random((n, 2))
    r = np.sqrt(u[:, 0])
    phi = 2 * np.pi * u[:, 1]
    cos_dirs = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - r * r)], axis=1)
    assert chi2_sphere(cos_dirs, n, oracles.pdf_cosine_hemisphere, "self_ok", 0.01).passed
    uniform_hemi = lambda d: np.where(d[:, 2] > 0, 1 / (2 * np.pi), 0.0)  # noqa: E731
    bad = chi2_sphere(cos_dirs, n, uniform_hemi, "self_wrong", 0.01)
    assert not bad.passed and "rejected" in bad.message
    over = chi2_sphere(cos_dirs, n, lambda d: 2 * oracles.pdf_cosine_hemisphere(d), "self_over", 0.01)
    assert not over.passed and "integrates" in over.message
    neg = chi2_sphere(cos_dirs, n, lambda d: d[:, 2] / np.pi, "self_negative", 0.01)
    assert not neg.passed and "negative" in neg.message
    leak = cos_dirs.copy()
    leak[:10, 2] *= -1
    z = chi2_sphere(leak, n, oracles.pdf_cosine_hemisphere, "self_zero_cells", 0.01)
    assert not z.passed and "zero pdf" in z.message
