"""BSDFs of kernels/bsdf/bsdf.h: chi^2 tests of bsdf_sample against bsdf_pdf, sample/pdf/eval
consistency, numpy oracles, reciprocity, the smooth dielectric (binomial test of the Fresnel lobe
choice, Snell's law, energy) and white-furnace tests."""
import numpy as np
import pytest

from pyrender_pmc.layout import MATERIAL
from pyrender_pmc.testing import oracles
from pyrender_pmc.testing.chi2 import SIGNIFICANCE, chi2_sphere, sidak_alpha
from pyrender_pmc.testing.probe import Probe as _ProbeBase, f4, as_f4_array  # noqa: F401

cl = pytest.importorskip("pyopencl")
scipy_stats = pytest.importorskip("scipy.stats")

N = 1_000_000
RADIANCE, IMPORTANCE = 0, 1
REFLECT, REFRACT = 0, 1
MAT_DIFFUSE, MAT_MIRROR, MAT_DIELECTRIC, MAT_CONDUCTOR, MAT_NULL_BSDF = 0, 1, 2, 3, 4
MAT_FLAG_SPECULAR = 1
GOLD_ETA, GOLD_K = (0.143, 0.374, 1.442), (3.983, 2.385, 1.603)
Z = np.array([0.0, 0.0, 1.0])

CONDUCTOR_ALPHAS = [0.1, 0.3, 0.7]
CONDUCTOR_THETAS = [10.0, 45.0, 80.0]
DIELECTRIC_CASES = [(+1, 0.0), (+1, 30.0), (+1, 60.0), (+1, 85.0), (-1, 0.0), (-1, 30.0), (-1, 40.0),
                    (-1, 45.0), (-1, 70.0)]  # (side of wo, theta_o); inside, the critical angle is 41.8 deg
FURNACE_THETAS = [0.0, 40.0, 75.0]
FURNACE_MATS = ["diffuse", "mirror", "null", "glass", "gold_0.1", "gold_0.3", "gold_0.7",
                "white_0.1", "white_0.3", "white_0.7"]
N_CHI2 = len(CONDUCTOR_ALPHAS) * len(CONDUCTOR_THETAS) + 3
N_DIELECTRIC_ENERGY = 4
N_STAT_TESTS = (N_CHI2 + len(DIELECTRIC_CASES) + N_DIELECTRIC_ENERGY
                + 2 * len(FURNACE_THETAS) * len(FURNACE_MATS))  # furnace: <= 1 and = reference
ALPHA = sidak_alpha(SIGNIFICANCE, N_STAT_TESTS)
Z_CRIT = float(scipy_stats.norm.isf(ALPHA / 2))


def make_materials():
    specs = {
        "diffuse": dict(type=MAT_DIFFUSE, albedo=(0.8, 0.5, 0.2)),
        "mirror": dict(type=MAT_MIRROR, flags=MAT_FLAG_SPECULAR, albedo=(0.9, 0.8, 0.7)),
        "glass": dict(type=MAT_DIELECTRIC, flags=MAT_FLAG_SPECULAR, ior=1.5, albedo=(1, 1, 1)),
        "tinted_glass": dict(type=MAT_DIELECTRIC, flags=MAT_FLAG_SPECULAR, ior=1.33, albedo=(0.9, 0.7, 0.5)),
        "null": dict(type=MAT_NULL_BSDF),
    }
    for a in CONDUCTOR_ALPHAS:
        # albedo is the conductor's tint (1 = untinted, as the scene loader's default)
        specs[f"gold_{a}"] = dict(type=MAT_CONDUCTOR, alpha=a, eta=GOLD_ETA, k=GOLD_K, albedo=(1, 1, 1))
        specs[f"white_{a}"] = dict(type=MAT_CONDUCTOR, alpha=a, eta=(0, 0, 0), k=(1, 1, 1), albedo=(1, 1, 1))  # F = 1
    specs["tinted_gold"] = dict(type=MAT_CONDUCTOR, alpha=CONDUCTOR_ALPHAS[1], eta=GOLD_ETA, k=GOLD_K,
                                albedo=(0.9, 0.6, 0.3))
    arr = np.zeros(len(specs), MATERIAL)
    index = {}
    for i, (name, s) in enumerate(specs.items()):
        index[name] = i
        arr[i]["type"] = s["type"]
        arr[i]["flags"] = s.get("flags", 0)
        arr[i]["ior"] = s.get("ior", 1.0)
        arr[i]["alpha"] = s.get("alpha", 0.0)
        arr[i]["albedo"][:3] = s.get("albedo", (0, 0, 0))
        arr[i]["eta"][:3] = s.get("eta", (0, 0, 0))
        arr[i]["k"][:3] = s.get("k", (0, 0, 0))
    return arr, index, specs




class Probe(_ProbeBase):
    def __init__(self, ctx):
        super().__init__(ctx)
        self.mats, self.index, self.specs = make_materials()
        self.mbuf = self.buf(self.mats)

    def sample(self, mat, wo, ns=Z, ng=Z, mode=RADIANCE, n=N, seed=1, step=0):
        frame = as_f4_array(np.stack([wo, ns, ng]))
        o = self.run("bsdf_samples", n, (n, 16), np.float32, self.mbuf, np.int32(self.index[mat]),
                     self.buf(frame), np.int32(mode), np.uint32(seed), np.uint32(step)).astype(np.float64)
        return dict(wi=o[:, 0:3], pdf=o[:, 3], weight=o[:, 4:7], ok=o[:, 7] > 0, lobe=o[:, 8].astype(int),
                    delta=o[:, 9].astype(int), pdf2=o[:, 10], f=o[:, 11:14], is_delta=o[:, 14] > 0)

    def eval_pdf(self, mat, wo, wi, ns=Z, ng=Z, mode=RADIANCE):
        wi = np.atleast_2d(wi)
        wo = np.broadcast_to(wo, wi.shape)
        o = self.run("bsdf_eval_pdf", wi.shape[0], (wi.shape[0], 4), np.float32, self.mbuf,
                     np.int32(self.index[mat]), self.buf(as_f4_array(wo)), self.buf(as_f4_array(wi)),
                     f4(ns), f4(ng), np.int32(mode)).astype(np.float64)
        return o[:, :3], o[:, 3]

    def pdf_fn(self, mat, wo, ns=Z, ng=Z):
        return lambda dirs: self.eval_pdf(mat, wo, dirs, ns, ng)[1]

    def specular(self, mat, wo, ns, ng, lobe, mode):
        wo = np.atleast_2d(wo)
        n = wo.shape[0]
        ns, ng = np.broadcast_to(ns, wo.shape), np.broadcast_to(ng, wo.shape)
        o = self.run("specular_probe", n, (2 * n, 4), np.float32, self.mbuf, np.int32(self.index[mat]),
                     self.buf(as_f4_array(wo)), self.buf(as_f4_array(ns)), self.buf(as_f4_array(ng)),
                     np.int32(lobe), np.int32(mode)).astype(np.float64).reshape(n, 2, 4)
        return o[:, 0, :3], o[:, 0, 3] > 0, o[:, 1, :3]


@pytest.fixture(scope="module")
def probe():
    from pyrender_pmc.device import get_context
    return Probe(get_context())


def dir_at(theta_deg, phi=1.0, n=Z):
    th = np.radians(theta_deg)
    local = np.array([np.sin(th) * np.cos(phi), np.sin(th) * np.sin(phi), np.cos(th)])
    return oracles.to_world(local, n) if n is not Z else local


def tilted(deg, phi=0.3):
    return dir_at(deg, phi)


def rel_close(a, b, rtol, atol=0.0):
    return np.abs(a - b) <= rtol * np.maximum(np.abs(a), np.abs(b)) + atol


def check_consistency(s, non_delta=True):
    """pdf with the sample == bsdf_pdf, weight == bsdf_eval |cos| / pdf (rel 1e-4)."""
    ok = s["ok"]
    assert np.all(np.isfinite(s["weight"][ok])) and np.all(s["weight"][ok] >= 0)
    if non_delta:
        assert np.all(s["delta"][ok] == 0)
        assert np.all(s["pdf"][ok] > 0)
        assert np.all(rel_close(s["pdf"][ok], s["pdf2"][ok], 1e-4)), "sample pdf != bsdf_pdf"
        cos = np.abs(s["wi"][ok] @ s["ns"])
        expect = s["f"][ok] * cos[:, None] / s["pdf"][ok][:, None]
        # rel 1e-4, plus the float32 rounding of the device's cosine (~3e-7 absolute), which matters
        # relative to tiny cosines (in importance mode f itself holds 1 / |wi.ns|)
        rtol = (1e-4 + 3e-7 / np.maximum(cos, 1e-12))[:, None]
        assert np.all(rel_close(s["weight"][ok], expect, rtol, 1e-7)), "weight != f |cos| / pdf"


# ---- chi^2 ------------------------------------------------------------------------------------

@pytest.mark.parametrize("alpha", CONDUCTOR_ALPHAS)
@pytest.mark.parametrize("theta", CONDUCTOR_THETAS)
@pytest.mark.statistical
def test_conductor_sampling_chi2(probe, alpha, theta):
    mat = f"gold_{alpha}"
    wo = dir_at(theta, 1.0)
    s = probe.sample(mat, wo, seed=int(100 * alpha + theta))
    s["ns"] = Z
    check_consistency(s)
    ok = s["ok"]
    # device eval / pdf against the numpy oracle on a subset of the samples
    wi = s["wi"][ok][:20000]
    f_ref = oracles.conductor_f(wo, wi, alpha, GOLD_ETA, GOLD_K)
    p_ref = oracles.conductor_pdf(wo, wi, alpha)
    f, p = s["f"][ok][:20000], s["pdf"][ok][:20000]
    assert np.all(rel_close(f, f_ref, 5e-4, 1e-6 * f_ref.max())), np.max(np.abs(f - f_ref) / f_ref)
    assert np.all(rel_close(p, p_ref, 5e-4, 1e-6 * p_ref.max()))
    r = chi2_sphere(s["wi"][ok], N, probe.pdf_fn(mat, wo), f"conductor_a{alpha}_t{theta}", ALPHA)
    assert r.passed, r.message


@pytest.mark.parametrize("case", ["flat", "tilted_ns"])
@pytest.mark.statistical
def test_diffuse_sampling_chi2(probe, case):
    ns = Z if case == "flat" else tilted(30.0)
    wo = dir_at(50.0, 2.0)
    s = probe.sample("diffuse", wo, ns=ns, seed=7)
    s["ns"] = ns
    check_consistency(s)
    ok = s["ok"]
    if case == "flat":
        assert ok.all()
        assert np.allclose(s["weight"], [0.8, 0.5, 0.2], rtol=1e-5)
    else:  # samples below the geometric surface are rejected: a sub-probability density
        assert 0.8 < ok.mean() < 1.0
    r = chi2_sphere(s["wi"][ok], N, probe.pdf_fn("diffuse", wo, ns=ns), f"diffuse_{case}", ALPHA)
    assert r.passed, r.message


@pytest.mark.statistical
def test_conductor_tilted_shading_normal_chi2(probe):
    ns = tilted(25.0, 2.5)
    wo = dir_at(40.0, 0.7)
    s = probe.sample("gold_0.3", wo, ns=ns, seed=8)
    s["ns"] = ns
    check_consistency(s)
    assert 0.5 < s["ok"].mean() < 1.0
    r = chi2_sphere(s["wi"][s["ok"]], N, probe.pdf_fn("gold_0.3", wo, ns=ns), "conductor_tilted_ns", ALPHA)
    assert r.passed, r.message


# ---- consistency, oracles, reciprocity ----------------------------------------------------------

@pytest.mark.parametrize("mat", ["diffuse", "gold_0.3", "white_0.1", "mirror", "glass", "tinted_glass", "null"])
@pytest.mark.parametrize("mode", [RADIANCE, IMPORTANCE])
def test_sample_pdf_eval_consistency(probe, mat, mode):
    rng = np.random.default_rng(3)
    delta = probe.specs[mat]["type"] in (MAT_MIRROR, MAT_DIELECTRIC)
    for _ in range(3):
        ng = oracles.uniform_sphere(1, rng)[0]
        ns = oracles.normalize(ng + 0.3 * oracles.uniform_sphere(1, rng)[0])
        wo = oracles.uniform_sphere(1, rng)[0]  # either side
        s = probe.sample(mat, wo, ns=ns, ng=ng, mode=mode, n=20000, seed=int(rng.integers(1 << 30)))
        s["ns"] = ns
        ok = s["ok"]
        assert np.all(s["is_delta"] == delta)
        if mat == "null":
            assert not ok.any()
            continue
        if delta:
            assert np.all(s["delta"][ok] == 1)
            assert np.all(s["pdf2"][ok] == 0) and np.all(s["f"][ok] == 0)  # eval / pdf are 0 for deltas
            assert np.all((s["pdf"][ok] > 0) & (s["pdf"][ok] <= 1))
        else:
            check_consistency(s)
        # every accepted wi is unit and on the side its lobe says
        wi = s["wi"][ok]
        assert np.allclose(np.linalg.norm(wi, axis=1), 1, atol=1e-5)
        side = np.sign(wo @ ng) * (wi @ ng)
        assert np.all(np.where(s["lobe"][ok] == REFLECT, side > 0, side < 0))


def test_conductor_eval_matches_oracle_in_any_frame(probe):
    rng = np.random.default_rng(4)
    for alpha in CONDUCTOR_ALPHAS:
        n = oracles.uniform_sphere(1, rng)[0]
        wo_l = oracles.uniform_sphere(1, rng)[0]
        wo_l[2] = abs(wo_l[2])
        wi_l = oracles.uniform_sphere(5000, rng)
        wo, wi = oracles.to_world(wo_l, n), oracles.to_world(wi_l, n)
        f, p = probe.eval_pdf(f"gold_{alpha}", wo, wi, ns=n, ng=n)
        f_ref = oracles.conductor_f(wo_l, wi_l, alpha, GOLD_ETA, GOLD_K)
        p_ref = oracles.conductor_pdf(wo_l, wi_l, alpha)
        assert np.all(rel_close(f, f_ref, 5e-4, 1e-5 * f_ref.max()))
        assert np.all(rel_close(p, p_ref, 5e-4, 1e-5 * p_ref.max()))
        assert np.all(f[wi_l[:, 2] < 0] == 0) and np.all(p[wi_l[:, 2] < 0] == 0)


@pytest.mark.parametrize("mat", ["diffuse", "gold_0.1", "gold_0.3", "gold_0.7"])
def test_reciprocity(probe, mat):
    rng = np.random.default_rng(6)
    ng = Z
    for ns in (Z, tilted(20.0)):
        wo = oracles.uniform_sphere(20000, rng)
        wi = oracles.uniform_sphere(20000, rng)
        wo[:, 2] = np.abs(wo[:, 2])
        wi[:, 2] = np.abs(wi[:, 2])
        out_a = probe.run("bsdf_eval_pdf", wo.shape[0], (wo.shape[0], 4), np.float32, probe.mbuf,
                          np.int32(probe.index[mat]), probe.buf(as_f4_array(wo)), probe.buf(as_f4_array(wi)),
                          f4(ns), f4(ng), np.int32(RADIANCE))
        out_b = probe.run("bsdf_eval_pdf", wo.shape[0], (wo.shape[0], 4), np.float32, probe.mbuf,
                          np.int32(probe.index[mat]), probe.buf(as_f4_array(wi)), probe.buf(as_f4_array(wo)),
                          f4(ns), f4(ng), np.int32(RADIANCE))
        fa, fb = out_a[:, :3].astype(np.float64), out_b[:, :3].astype(np.float64)
        assert np.count_nonzero(fa) > 0
        assert np.all(rel_close(fa, fb, 1e-4, 1e-7))


def test_importance_mode_shading_normal_correction(probe):
    rng = np.random.default_rng(9)
    ng, ns = Z, tilted(25.0)
    wo = oracles.uniform_sphere(5000, rng)
    wi = oracles.uniform_sphere(5000, rng)
    for mat in ("diffuse", "gold_0.3"):
        fr = probe.run("bsdf_eval_pdf", 5000, (5000, 4), np.float32, probe.mbuf, np.int32(probe.index[mat]),
                       probe.buf(as_f4_array(wo)), probe.buf(as_f4_array(wi)), f4(ns), f4(ng),
                       np.int32(RADIANCE)).astype(np.float64)
        fi = probe.run("bsdf_eval_pdf", 5000, (5000, 4), np.float32, probe.mbuf, np.int32(probe.index[mat]),
                       probe.buf(as_f4_array(wo)), probe.buf(as_f4_array(wi)), f4(ns), f4(ng),
                       np.int32(IMPORTANCE)).astype(np.float64)
        corr = np.abs(wo @ ns) * np.abs(wi @ ng) / (np.abs(wo @ ng) * np.abs(wi @ ns))
        assert np.all(rel_close(fi[:, :3], fr[:, :3] * corr[:, None], 2e-4, 1e-7))
        assert np.array_equal(fi[:, 3], fr[:, 3])  # the pdf does not depend on the mode


# ---- smooth dielectric -----------------------------------------------------------------------

def dielectric_frame(side, theta):
    wo = dir_at(theta, 0.8)
    return wo * np.array([1, 1, side])  # side -1: wo below the surface, i.e. inside the object


@pytest.mark.parametrize("side,theta", DIELECTRIC_CASES)
def test_dielectric_lobe_frequency_binomial(probe, side, theta):
    n = 250_000
    wo = dielectric_frame(side, theta)
    eta = 1.5 if side > 0 else 1 / 1.5
    F = float(oracles.fresnel_dielectric(abs(wo[2]), eta))
    s = probe.sample("glass", wo, mode=RADIANCE, n=n, seed=int(10 * theta) + (side > 0))
    assert s["ok"].all() and np.all(s["delta"] == 1)
    refl = s["lobe"] == REFLECT
    k = int(refl.sum())
    if F >= 1.0:  # total internal reflection
        assert k == n
        assert np.allclose(s["pdf"], 1.0) and np.allclose(s["weight"], 1.0, rtol=1e-6)
        return
    p = scipy_stats.binomtest(k, n, F).pvalue
    assert p >= ALPHA, f"reflect fraction {k / n:.5f} vs Fresnel {F:.5f} (p = {p:.3g})"
    # selection probabilities and weights (radiance: refraction scaled by 1 / eta^2)
    assert np.allclose(s["pdf"][refl], F, rtol=1e-4) and np.allclose(s["pdf"][~refl], 1 - F, rtol=1e-4)
    assert np.allclose(s["weight"][refl], 1.0, rtol=1e-5)
    assert np.allclose(s["weight"][~refl], 1.0 / eta ** 2, rtol=1e-5)


def test_dielectric_directions_snell_and_reflection(probe):
    rng = np.random.default_rng(10)
    m = 20000
    ng = oracles.uniform_sphere(m, rng)
    wo = oracles.uniform_sphere(m, rng)
    for mat, ior in (("glass", 1.5), ("tinted_glass", 1.33)):
        albedo = np.array(probe.specs[mat]["albedo"], float)
        cos_o = np.sum(wo * ng, axis=1)
        n_side = ng * np.sign(cos_o)[:, None]
        eta = np.where(cos_o > 0, ior, 1 / ior)
        F = oracles.fresnel_dielectric(np.abs(cos_o), eta)
        for mode in (RADIANCE, IMPORTANCE):
            wr, okr, tr = probe.specular(mat, wo, ng, ng, REFLECT, mode)
            assert okr.all()
            ref = oracles.reflect(wo, n_side)
            assert np.abs(wr - ref).max() < 1e-5
            assert np.all(rel_close(tr, F[:, None] * albedo, 1e-4, 1e-6))
            wt, okt, tt = probe.specular(mat, wo, ng, ng, REFRACT, mode)
            tir = F >= 1.0
            assert np.array_equal(okt, ~tir)
            i = np.nonzero(~tir)[0]
            ref_t = np.stack([oracles.refract(wo[j], n_side[j], eta[j]) for j in i[:3000]])
            assert np.abs(wt[i[:3000]] - ref_t).max() < 1e-5
            # Snell: the tangential parts satisfy n_i sin_i = n_t sin_t, opposite tangent directions
            tan_o = wo[i] - np.sum(wo[i] * n_side[i], axis=1)[:, None] * n_side[i]
            tan_t = wt[i] - np.sum(wt[i] * n_side[i], axis=1)[:, None] * n_side[i]
            assert np.abs(tan_o + eta[i][:, None] * tan_t).max() < 1e-5
            assert np.all(np.sum(wt[i] * n_side[i], axis=1) < 0)
            scale = 1 / eta[i] ** 2 if mode == RADIANCE else np.ones(i.size)
            # 1 - F is steep at grazing angles and at the critical angle: allow for the float32
            # rounding of the device's cosine (2e-7) through the oracle's derivative
            h = 1e-7
            c = np.abs(cos_o[i])
            dF = np.abs(oracles.fresnel_dielectric(np.minimum(c + h, 1), eta[i])
                        - oracles.fresnel_dielectric(np.maximum(c - h, 0), eta[i])) / (2 * h)
            expect = ((1 - F[i]) * scale)[:, None] * albedo
            tol = (1e-4 * expect + (2e-7 * dF * scale)[:, None] * albedo) + 1e-7
            assert np.all(np.abs(tt[i] - expect) <= tol)


def test_specular_bounce_impossible_lobes(probe):
    wo = np.array([dir_at(30.0), dir_at(60.0) * [1, 1, -1]])
    for mat in ("mirror",):
        _, ok, tp = probe.specular(mat, wo, Z, Z, REFLECT, RADIANCE)
        assert ok.all() and np.allclose(tp, probe.specs[mat]["albedo"], rtol=1e-6)
        _, ok, _ = probe.specular(mat, wo, Z, Z, REFRACT, RADIANCE)
        assert not ok.any()
    for mat in ("diffuse", "gold_0.3", "null"):
        _, ok, _ = probe.specular(mat, wo, Z, Z, REFLECT, RADIANCE)
        assert not ok.any()
    _, ok, _ = probe.specular("glass", dir_at(60.0) * [1, 1, -1], Z, Z, REFRACT, RADIANCE)  # TIR
    assert not ok.any()


def test_specular_importance_shading_correction(probe):
    ns, ng = tilted(10.0), Z
    wo = np.array([dir_at(t, p) for t in (20.0, 50.0) for p in (0.0, 2.0, 4.0)])
    for mat, lobe in (("mirror", REFLECT), ("glass", REFLECT), ("glass", REFRACT)):
        wr, okr, tr = probe.specular(mat, wo, ns, ng, lobe, RADIANCE)
        wi, oki, ti = probe.specular(mat, wo, ns, ng, lobe, IMPORTANCE)
        assert np.array_equal(okr, oki) and okr.all()
        corr = np.abs(wo @ ns) * np.abs(np.sum(wi * ng, 1)) / (np.abs(wo @ ng) * np.abs(np.sum(wi * ns, 1)))
        expect = tr * corr[:, None]
        if lobe == REFRACT:
            eta = 1.5
            expect = expect * eta ** 2  # importance mode has no 1 / eta^2
        assert np.all(rel_close(ti, expect, 1e-4, 1e-7))


@pytest.mark.parametrize("side,theta", [(+1, 0.0), (+1, 60.0), (-1, 30.0), (-1, 60.0)])
def test_dielectric_energy(probe, side, theta):
    wo = dielectric_frame(side, theta)
    s = probe.sample("glass", wo, mode=IMPORTANCE, n=200_000, seed=5)
    # importance mode: reflect F / F and refract (1 - F) / (1 - F): every weight is 1, the sum is 1
    assert np.allclose(s["weight"], 1.0, rtol=1e-5)
    s = probe.sample("glass", wo, mode=RADIANCE, n=200_000, seed=6)
    eta = 1.5 if side > 0 else 1 / 1.5
    F = float(oracles.fresnel_dielectric(abs(wo[2]), eta))
    w = s["weight"][:, 0]
    expect = F + (1 - F) / eta ** 2
    se = w.std() / np.sqrt(w.size)
    assert abs(w.mean() - expect) <= Z_CRIT * se + 1e-6


# ---- white furnace ---------------------------------------------------------------------------

def furnace_reference(probe, mat, wo):
    sp = probe.specs[mat]
    t = sp["type"]
    if t in (MAT_DIFFUSE, MAT_MIRROR):
        return np.array(sp["albedo"], float), 0.0
    if t == MAT_NULL_BSDF:
        return np.zeros(3), 0.0
    if t == MAT_DIELECTRIC:  # importance mode
        return np.array(sp["albedo"], float), 0.0
    return oracles.conductor_albedo(wo, sp["alpha"], sp["eta"], sp["k"], n=384)


@pytest.mark.parametrize("mat", FURNACE_MATS)
@pytest.mark.parametrize("theta", FURNACE_THETAS)
@pytest.mark.statistical
def test_white_furnace(probe, mat, theta):
    """E[weight] = integral of f |cos| dwi (failed samples count 0): <= 1 for every material, the albedo
    for diffuse / mirror, and the quadrature value for the GGX conductor (eta = 0 gives F = 1: the
    single-scattering energy loss of the microfacet model is all that remains)."""
    wo = dir_at(theta, 0.5)
    s = probe.sample(mat, wo, mode=IMPORTANCE, n=N, seed=int(theta) + 17)
    w = np.where(s["ok"][:, None], s["weight"], 0.0)
    mean = w.mean(axis=0)
    se = w.std(axis=0) / np.sqrt(w.shape[0])
    ref, qerr = furnace_reference(probe, mat, wo)
    tol = Z_CRIT * se + 3 * qerr + 1e-5
    assert np.all(mean - Z_CRIT * se <= 1.0), f"furnace > 1: {mean} +- {se}"
    assert np.all(np.abs(mean - ref) <= tol), f"furnace {mean} +- {se}, expected {ref} (+- {qerr})"
    if mat.startswith("white"):
        assert np.all(ref <= 1.0) and np.all(ref > 0.45)  # single scattering: 0.50 at alpha 0.7, normal incidence


def test_conductor_tint_scales_f(probe):
    """The scene's conductor tint (stored in Material.albedo) multiplies f per channel; the pdf is unchanged."""
    rng = np.random.default_rng(21)
    wo = oracles.uniform_sphere(4000, rng)
    wi = oracles.uniform_sphere(4000, rng)
    wo[:, 2] = np.abs(wo[:, 2])
    wi[:, 2] = np.abs(wi[:, 2])
    out = {}
    for mat in ("gold_0.3", "tinted_gold"):
        out[mat] = probe.run("bsdf_eval_pdf", 4000, (4000, 4), np.float32, probe.mbuf, np.int32(probe.index[mat]),
                             probe.buf(as_f4_array(wo)), probe.buf(as_f4_array(wi)), f4(Z), f4(Z),
                             np.int32(RADIANCE)).astype(np.float64)
    tint = np.array(probe.specs["tinted_gold"]["albedo"], float)
    assert np.count_nonzero(out["gold_0.3"][:, :3]) > 0
    np.testing.assert_allclose(out["tinted_gold"][:, :3], out["gold_0.3"][:, :3] * tint, rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(out["tinted_gold"][:, 3], out["gold_0.3"][:, 3])
