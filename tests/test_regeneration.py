"""Regeneration pools of PMC-ER-E (issue 9): the perceptual-variance pixel pool, the light-traced caustics
pool and the weights that keep the image unbiased (docs/regeneration.md)."""
import math

import numpy as np
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings
from pyrender_pmc.integrators.pmc import constants
from pyrender_pmc.integrators.pmc.pools import (CausticWeighting, VariancePixelPool, caustic_weights,
                                               in_caustic_class, tvi)
from pyrender_pmc.scene.device import DeviceScene, camera_record

from pmc_probes import CLIGHT, LE, camera_rays, caustic_target, mirror_scene, seed_only_iteration_images


# ---- tvi and the perceptual-variance pool ------------------------------------------------------------

def test_tvi_published_breakpoints():
    # Ferwerda 1996 photopic: flat -0.72 below log L = -2.6, Weber (log L - 1.255) above 1.9
    assert tvi(10 ** -4.0) == pytest.approx(10 ** -0.72)
    assert tvi(10 ** -2.6) == pytest.approx(10 ** -0.72, rel=1e-3)
    assert tvi(100.0) == pytest.approx(10 ** (2 - 1.255))
    assert tvi(1.0) == pytest.approx(10 ** (0.65 ** 2.7 - 0.72))
    # the published pieces meet to within 0.75 % at the upper breakpoint (0.6476 vs 0.645 in log10)
    assert tvi(10 ** 1.9 * (1 - 1e-6)) == pytest.approx(tvi(10 ** 1.9 * (1 + 1e-6)), rel=7.5e-3)


def _synthetic_track(rng, H=8, W=8, n=64):
    mean = rng.uniform(0.1, 2.0, (H, W))
    sd = rng.uniform(0.0, 1.0, (H, W))
    sd[0, 0] = 0.0
    return {"count": np.full((H, W), float(n)), "sum_lum": mean * n, "sum_lum2": (sd ** 2 + mean ** 2) * n,
            "sum": np.zeros((H, W, 3))}, mean, sd


def test_variance_pool_counts_follow_beta_and_R_sums_to_n_uniform():
    rng = np.random.default_rng(1)
    track, mean, sd = _synthetic_track(rng)
    pool = VariancePixelPool(n_uniform=2, n_variance=4000, display_scale=50.0)
    beta_want = sd ** 2 / tvi(50.0 * mean)
    tot = np.zeros(mean.shape)
    reps = 20
    for _ in range(reps):
        counts, R = pool.plan(rng, track, mean.shape)
        np.testing.assert_allclose(pool.beta, beta_want, rtol=1e-9)
        assert pool.beta[0, 0] == 0 and counts[0, 0] == 2
        np.testing.assert_allclose(counts * R, 2.0)            # sum of R over a pixel's positions
        assert counts.sum() == 2 * mean.size + 4000
        tot += counts - 2
    p = beta_want.ravel() / beta_want.sum()
    exp = reps * 4000 * p
    sel = exp > 5
    chi2 = (((tot.ravel() - exp)[sel] ** 2) / exp[sel]).sum()
    assert stats.chi2.sf(chi2, sel.sum() - 1) > 1e-4
    assert pool.fix_display_scale(track) == 50.0


def test_variance_cap_bounds_each_pixel_and_keeps_the_pool_size():
    """variance_cap = c: no pixel gets more than c N_uniform extra positions, the excess goes to the other
    pixels with β > 0 (the pool keeps its size while they have room), R still sums to N_uniform."""
    rng = np.random.default_rng(4)
    beta = np.full((8, 8), 1e-3)
    beta[3, 5] = 10.0                      # one firefly pixel would take ~99 % of the pool
    beta[0, 0] = 0.0
    from pyrender_pmc.integrators.pmc.pools.variance import variance_counts
    free = variance_counts(rng, beta, 2000)
    assert free[3, 5] > 1900
    capped = variance_counts(rng, beta, 2000, cap=40)
    assert capped.max() == 40 and capped.sum() == 2000 and capped[0, 0] == 0
    full = variance_counts(rng, beta, 10_000, cap=40)   # 63 pixels x 40 < 10 000: every pixel full
    assert full.sum() == 63 * 40 and full[0, 0] == 0
    track = dict(count=np.full((8, 8), 16.0), sum_lum=np.full((8, 8), 16.0), sum_lum2=16.0 * (1.0 + beta))
    pool = VariancePixelPool(n_uniform=2, n_variance=2000, display_scale=50.0, cap=20)
    counts, R = pool.plan(rng, track, beta.shape)
    assert (counts - 2).max() <= 40 and counts.sum() == 2 * 64 + 2000
    np.testing.assert_allclose(counts * R, 2.0)


def test_variance_pool_default_display_scale_maps_prepass_mean_to_100():
    rng = np.random.default_rng(2)
    track, mean, _ = _synthetic_track(rng)
    pool = VariancePixelPool(1, 10)
    assert pool.fix_display_scale(track) * mean.mean() == pytest.approx(100.0)


# ---- the caustics pool -------------------------------------------------------------------------------

def test_caustic_class_signature():
    """The kernels' one caustic-class test (path_class.h, through path_signature's verdict bit) on every
    rule of 𝒞, read back by the host's in_caustic_class; and the fields packed as constants.h says."""
    from pyrender_pmc.testing.probe import Probe
    probe = Probe(pp.get_context(), "testing/pmc_probe.cl")
    # (n vertices, x1 specular, specular vertices, interior emitter)
    fields = np.array([(4, 0, 1, 0), (3, 0, 1, 0), (5, 1, 1, 0), (6, 0, 0, 0), (6, 0, 1, 1), (7, 0, 3, 0),
                       (0, 0, 0, 0), (300, 0, 200, 0)], np.int32)
    sig = probe.run("probe_path_signature", len(fields), len(fields), np.int32, probe.buf(fields))
    assert in_caustic_class(sig).tolist() == [True, False, False, False, False, True, False, True]
    assert in_caustic_class(sig & ~constants.PATH_SIG_CAUSTIC_CLASS).tolist() == [False] * len(fields)
    n, v1, ns, em = fields.T
    packed = (np.minimum(n, constants.PATH_SIG_N_MASK) | constants.PATH_SIG_V1_SPEC * v1
              | np.minimum(ns, constants.PATH_SIG_NSPEC_MASK) << constants.PATH_SIG_NSPEC_SHIFT
              | constants.PATH_SIG_INTERIOR_EMITTER * em)
    assert (sig & ~constants.PATH_SIG_CAUSTIC_CLASS).tolist() == packed.tolist()
    assert caustic_weights("constant", 0.0, 100, 1, 50)[:2] == (0.0, 1.0)
    w_E, w_L, ne, ls = caustic_weights("constant", 0.1, 100, 2, 20)
    assert ne == pytest.approx(20) and w_E == pytest.approx(0.5) and w_E + w_L == 1 and ls == 1
    # the paper's R on both, light energies x N_L / N_expect: the same weighted light energy
    pE, pL, _, pls = caustic_weights("paper", 0.1, 100, 2, 30)
    assert pE == pL == pytest.approx(20 / 50) and pL * pls == pytest.approx(caustic_weights(
        "constant", 0.1, 100, 2, 30)[1])
    with pytest.raises(Exception, match="R_G2C > 0"):
        caustic_weights("paper", 0.0, 100, 2, 30)
    bE, bL, bne, bls = caustic_weights("balance", 0.1, 100, 2, 20)   # per path: no constants
    assert math.isnan(bE) and math.isnan(bL) and bne == pytest.approx(20) and bls == 1
    with pytest.raises(Exception, match="not implemented"):
        caustic_weights("heuristic", 0.1, 100, 2, 20)


def test_light_pool_alone_equals_the_mirrored_irradiance():
    """Floor + planar mirror + small light facing it (E D S L only): the caustics pool's seeds, splatted
    with f / N_uniform at their raster points (no chains), against the analytic image."""
    res = 16
    sc = mirror_scene(res)
    ds = DeviceScene(sc, pp.device.get_context(), resolution=(res, res), max_segments=3)
    drv = PMCERE(ds, PMCSettings(population=64, regeneration="caustics", n_caustics=200_000, n_uniform=1,
                                 pt_classes=()), seed=5)
    pool = drv.caustics_pool
    reps = 12
    imgs = np.zeros((reps, res, res))
    for r in range(reps):
        b = pool.draw(drv.draw_context())
        ix, iy = np.floor(b.positions[:, 0]).astype(int), np.floor(b.positions[:, 1]).astype(int)
        np.add.at(imgs[r], (iy, ix), b.W)
    assert pool.stats()["seeds_kept"] > 0
    ref = mirror_caustic_reference(sc, res)
    _assert_mirror_blocks_agree(imgs, ref)


def mirror_caustic_reference(sc, res, with_emitter=False):
    """The mirror scene's analytic image (E D S L only; with_emitter: plus the light quad the camera sees,
    E L): per pixel, mean over the pixel and integral over the light of C(u, y)."""
    rng = np.random.default_rng(7)
    cam = camera_record(sc)[0]
    n = 8192                    # (u, y) samples per pixel
    area = float(np.linalg.norm(np.cross(CLIGHT[1] - CLIGHT[0], CLIGHT[3] - CLIGHT[0])))
    ref = np.zeros((res, res))
    for j in range(res):
        u = np.stack([np.repeat(np.arange(res), n) + rng.random(res * n), j + rng.random(res * n)], -1)
        y = CLIGHT[0] + rng.random((res * n, 1)) * (CLIGHT[1] - CLIGHT[0]) + \
            rng.random((res * n, 1)) * (CLIGHT[3] - CLIGHT[0])
        ref[j] = caustic_target(cam, u, y)[0].reshape(res, n).mean(1) * area
        if with_emitter:   # the light faces +y, the camera above it sees its emitting side
            o, d = camera_rays(cam, u)
            s2 = (CLIGHT[0, 1] - o[1]) / d[:, 1]
            bc = o[None] + s2[:, None] * d
            seen = (s2 > 0) & (np.abs(bc[:, 0]) <= 0.25) & (np.abs(bc[:, 2]) <= 0.25)
            ref[j] += LE * seen.reshape(res, n).mean(1)
    assert ref.max() > 0
    return ref


def _assert_mirror_blocks_agree(imgs, ref):
    """z-test per 4x4 region over the repetitions (imgs: (reps, res, res) luminance), whole image 2 %."""
    reps, res = imgs.shape[0], imgs.shape[1]
    B = 4
    blk = imgs.reshape(reps, res // B, B, res // B, B).sum(axis=(2, 4))
    rb = ref.reshape(res // B, B, res // B, B).sum(axis=(1, 3))
    m, se = blk.mean(0), blk.std(0, ddof=1) / math.sqrt(reps)
    lit = rb > 0.01 * rb.max()
    z = (m[lit] - rb[lit]) / np.maximum(se[lit], 1e-3 * rb[lit])
    assert np.all(np.abs(z) < stats.t.isf(1e-4 / lit.sum(), reps - 1)), (z, m, rb)
    assert np.all(m[~lit] <= 0.02 * rb.max() + 3 * se[~lit])
    print("mirror seeds / analytic:", m.sum() / rb.sum(), "max abs z:", np.abs(z).max(), "lit blocks:", lit.sum())
    # whole image within 2 %
    assert m.sum() == pytest.approx(rb.sum(), rel=0.02)



# ---- every mode estimates the image: the seed measure (no chains) and the chains ---------------------

# the seed-measure test: 4 positions per pixel per iteration (1 spp iterations of the eye-found caustic are
# so skewed that 40 of them often miss it altogether) and 65536 light paths (power against a 5 % planted
# weight error on the caustic: t = 6 to 10 at 40 iterations, |t| < 2.2 without it, seeds 3-5)
SEED_MEASURE = {"stratified": dict(n_uniform=4), "variance": dict(n_uniform=4, n_variance=4096),
                "caustics": dict(n_uniform=4, n_caustics=65536),
                "variance+caustics": dict(n_uniform=4, n_variance=4096, n_caustics=65536)}
RES = 32


@pytest.fixture(scope="module")
def cbox_ref(cbox_path):
    from test_cbox_reference import load_reference
    ref, _, _ = load_reference()
    f = ref.shape[0] // RES
    return pp.load_scene(cbox_path), ref.reshape(RES, f, RES, f, 3).mean(axis=(1, 3))


@pytest.fixture(scope="module")
def cbox_ds32(cbox_ref):
    return DeviceScene(cbox_ref[0], pp.device.get_context(), resolution=(RES, RES))


def lum(a):
    return a[..., :3] @ np.array([0.212671, 0.715160, 0.072169])


def seed_measure_images(ds, mode, iterations, seed=3, planted=0.0, monkeypatch=None, weights="constant", **extra):
    """Per outer iteration, the image the seeds alone estimate: every seed paid f R at its raster point
    (the flush) plus the split classes, divided by N_uniform — the expectation of the chains' deposits."""
    if planted:
        monkeypatch.setattr(CausticWeighting, "PLANTED_WEIGHT_ERROR", planted)
    d = PMCERE(ds, PMCSettings(population=64, regeneration=mode, caustic_weights=weights,
                               **{**SEED_MEASURE[mode], **extra}), seed=seed)
    return seed_only_iteration_images(d, iterations), d


def _t(samples, ref):
    return (samples.mean() - ref) / (samples.std(ddof=1) / math.sqrt(len(samples)))


CAUSTIC = (slice(29, 31), slice(20, 25))   # the caustic under the glass sphere at 32x32 (test_pmc.py)


def _assert_seed_measure_agrees(imgs, ref):
    n_iter = len(imgs)
    crit = stats.t.isf(1e-4, n_iter - 1)
    tg = _t(lum(imgs).mean(axis=(1, 2)), lum(ref).mean())
    tc = _t(lum(imgs[:, CAUSTIC[0], CAUSTIC[1]]).mean(axis=(1, 2)), lum(ref[CAUSTIC]).mean())
    # per 8x8 block, over 8 groups of iterations: a single 1-spp iteration of a 4x4 block is so skewed
    # (rare eye-found caustics) that a χ² over t-statistics rejects even the stratified pool; 8x8 blocks
    # of grouped iterations with a Bonferroni bound do not (600 iterations: global ratio 1.0014 variance,
    # 1.0004 stratified)
    g = lum(imgs).reshape(8, n_iter // 8, 4, 8, 4, 8).mean(axis=(1, 3, 5))
    rb = lum(ref).reshape(4, 8, 4, 8).mean(axis=(1, 3))
    tb = (g.mean(0) - rb) / (g.std(0, ddof=1) / math.sqrt(8))
    assert abs(tg) < crit, f"whole image t = {tg:.2f}"
    assert abs(tc) < crit, f"caustic t = {tc:.2f}"
    assert np.abs(tb).max() < stats.t.isf(1e-3 / 32, 7), f"block t {np.round(tb, 1)}"
    return tg, tc


@pytest.mark.parametrize("mode", list(SEED_MEASURE) + ["caustics/paper", "caustics/balance",
                                                        "variance+caustics/balance"])
@pytest.mark.statistical
def test_seed_measure_of_each_mode_equals_the_image(cbox_ref, cbox_ds32, mode):
    """With fixed pools and seeds, the expected deposited energy per pixel (= the seeds' weighted energy,
    which the chains conserve) equals the stratified case's, i.e. the image."""
    mode, _, weights = mode.partition("/")
    imgs, d = seed_measure_images(cbox_ds32, mode, 40, weights=weights or "constant")
    _assert_seed_measure_agrees(imgs, cbox_ref[1])
    if "caustics" in mode:
        st = d.pools[-1].stats()
        assert st["light_paths"] == 40 * d.settings.n_caustics and 0 < st["seeds_kept"] <= st["candidates"]
        cw = d.caustics_pool.weighting
        if weights == "paper":
            assert cw.w_E == cw.w_L and cw.light_scale > 1
        elif weights == "balance":
            eye, light = d.batches[-2], d.batches[-1]
            assert cw.per_path and np.all((light.R > 0) & (light.R <= 1)) and np.all(eye.R <= 1)
        else:
            assert 0 < cw.w_E < 1 and cw.w_E + cw.w_L == pytest.approx(1.0)


def test_seed_measure_with_a_variance_cap_equals_the_image(cbox_ref, cbox_ds32):
    """The capped variance pool (variance_cap=1: at most N_uniform extra positions per pixel) keeps the
    seed measure: the cap changes where positions go, never the weights' sum per pixel."""
    imgs, d = seed_measure_images(cbox_ds32, "variance", 40, variance_cap=1)
    _assert_seed_measure_agrees(imgs, cbox_ref[1])
    assert d.pools[0].stats()["max_positions_per_pixel"] <= 2 * d.settings.n_uniform


@pytest.mark.parametrize("weights", ["constant", "balance"])
@pytest.mark.statistical
def test_planted_weight_error_fails(cbox_ref, cbox_ds32, monkeypatch, weights):
    imgs, d = seed_measure_images(cbox_ds32, "caustics", 40, planted=0.05, monkeypatch=monkeypatch,
                                  weights=weights)
    if weights == "constant":
        assert d.caustics_pool.weighting.w_E + d.caustics_pool.weighting.w_L == pytest.approx(1.05)
    with pytest.raises(AssertionError, match="caustic t"):
        _assert_seed_measure_agrees(imgs, cbox_ref[1])


# ---- caustic_weights="balance": per-path weights from both techniques' densities --------------------

def _balance_driver(ds, defines=None, population=512, **kw):
    d = PMCERE(ds, PMCSettings(population=population, regeneration="caustics", caustic_weights="balance",
                               **{**dict(n_uniform=4, n_caustics=8192), **kw}), seed=4, defines=defines)
    d.estimate_mean_energy()
    return d


def _balance_weights_of_stored_paths(d, n_eye_pp=16):
    """(light: kernel w_L, (p_E, p_L, w_E, w_L) of the stored paths, their vertices), (eye: the same for the
    eye seeds in the caustic class): each stored path evaluated from both sides (technique_pdf.h)."""
    from pyrender_pmc import layout
    from pyrender_pmc.integrators.pmc.pools import stratified_positions
    pop = d.population
    b = d.caustics_pool.draw(d.draw_context())
    n = min(b.n, pop.P)
    b.record(np.arange(n), np.arange(n), b.R[:n])
    pop.sync()

    def verts():
        v = np.empty(pop.P * d.maxv, layout.PATH_VERTEX)
        pop.cl.enqueue_copy(pop.queue, v, pop.verts)
        pop.sync()
        return v.reshape(pop.P, d.maxv)

    light = (b.R[:n], pop.technique_weights(np.arange(n), *pop.balance), verts()[:n])
    pos = stratified_positions(d.rng, d.width, d.height, np.full(d.n_pixels, n_eye_pp))
    ids = d.new_path_ids(pos.shape[0])
    _, W, _, _, sig = pop.trace_energies(pos, ids, np.ones(pos.shape[0], np.float32), constants.POOL_PIXEL,
                                         d.pt_mask)
    wk = pop.last_weights
    sel = np.nonzero(in_caustic_class(sig) & (W > 0))[0][:pop.P]
    assert sel.size > 0
    pop.record(pos[sel], ids[sel], np.ones(sel.size, np.float32), constants.POOL_PIXEL, d.pt_mask,
               np.arange(sel.size))
    eye = (wk[sel], pop.technique_weights(np.arange(sel.size), *pop.balance), verts()[:sel.size])
    return light, eye


def _assert_balance_weights_consistent(light, eye):
    for w_kernel, tw, _ in (light, eye):
        assert np.all(np.isfinite(tw)) and np.all(tw[:, 2:] >= 0) and np.all(tw[:, 2:] <= 1)
        np.testing.assert_allclose(tw[:, 2] + tw[:, 3], 1.0, atol=1e-4)   # w_E (eye side) + w_L (light side)
    np.testing.assert_allclose(light[0], light[1][:, 3], atol=1e-5)   # the light seeds' R is their path's w_L
    np.testing.assert_allclose(eye[0], eye[1][:, 2], atol=1e-5)       # the eye seeds' factor is their path's w_E


def test_balance_weights_sum_to_one_and_match_the_mirror_densities():
    """Mirror scene (E D S L): both techniques' weights of the same stored path sum to 1, the seeds carry
    them, and the densities are the analytic ones: p_E = N_pixels We cos_cam |cos_1| / d^2 x 1/pi (raster
    point uniform in its pixel, cosine BSDF sample at the floor; the mirror is a delta), p_L = pmf/area x
    1/pi (cosine emission, projected solid angle); the G of the floor-mirror-light edge cancels."""
    res = 16
    sc = mirror_scene(res)
    ds = DeviceScene(sc, pp.device.get_context(), resolution=(res, res), max_segments=3)
    d = _balance_driver(ds, pt_classes=())
    light, eye = _balance_weights_of_stored_paths(d)
    _assert_balance_weights_consistent(light, eye)
    cam = camera_record(sc)[0]
    area = float(np.linalg.norm(np.cross(CLIGHT[1] - CLIGHT[0], CLIGHT[3] - CLIGHT[0])))
    for _, tw, v in (light, eye):
        assert np.all(v[:, 3]["light"] >= 0) and np.all(v[:, 2]["flags"] & 4)   # camera, floor, mirror, light
        o = v[:, 0]["p"][:, :3]
        dc = v[:, 1]["p"][:, :3] - o
        d2 = (dc * dc).sum(1)
        w = dc / np.sqrt(d2)[:, None]
        cos_cam = np.abs(w @ np.asarray(cam["forward"][:3], np.float64))
        cos1 = np.abs(w[:, 1])                       # the floor's normal is +y
        We = 1.0 / (float(cam["image_plane_area"]) * cos_cam ** 4)
        pE = res * res * We * cos_cam * cos1 / d2 / math.pi
        pL = 1.0 / area / math.pi
        np.testing.assert_allclose(tw[:, 0], pE, rtol=2e-3)
        np.testing.assert_allclose(tw[:, 1], pL, rtol=2e-3)
        nE, nL = d.population.balance
        np.testing.assert_allclose(tw[:, 2], nE * pE / (nE * pE + nL * pL), rtol=2e-3, atol=1e-7)


def test_balance_weights_sum_to_one_on_the_cornell_box(cbox_ds32):
    """The glass sphere's caustics (refraction chains, D D S S L through the NEE branch, longer paths):
    both sides' weights of every stored path sum to 1; a planted error in the light side's density (its
    emission pdf loses the 1/cos: -D PMC_TEST_PL_DROP_COSINE) breaks it."""
    d = _balance_driver(cbox_ds32)
    light, eye = _balance_weights_of_stored_paths(d, n_eye_pp=32)
    _assert_balance_weights_consistent(light, eye)
    assert np.any(light[2]["flags"][:, 2:6] & 16)   # some stored paths refract
    print("balance w_E: light seeds", light[1][:, 2].mean(), "eye seeds", eye[1][:, 2].mean())
    bad = _balance_driver(cbox_ds32, defines={"PMC_TEST_PL_DROP_COSINE": 1})
    with pytest.raises(AssertionError):
        _assert_balance_weights_consistent(*_balance_weights_of_stored_paths(bad, n_eye_pp=32))


def test_seed_measure_of_the_mirror_caustic_with_balance_weights():
    """Eye seeds (w_E(x)) and light seeds (w_L(x)) of the mirror scene, every seed flushed, against the
    analytic image."""
    res = 16
    sc = mirror_scene(res)
    ds = DeviceScene(sc, pp.device.get_context(), resolution=(res, res), max_segments=3)
    imgs, d = seed_measure_images(ds, "caustics", 12, weights="balance")
    assert d.caustics_pool.weighting.per_path and d.stats["caustic_w_E"] is None
    ref_c = mirror_caustic_reference(sc, res)
    seen = mirror_caustic_reference(sc, res, with_emitter=True) > ref_c + 1e-9
    # the pixels that see the light (E L, a split class splatted at 4 stratified positions: noisy edges)
    # are left out: there the image keeps the reference value
    L = lum(imgs)
    L[:, seen] = ref_c[seen]
    _assert_mirror_blocks_agree(L, ref_c)


# The chains of each mode (and every weight option x r_mode, slow) against the reference: the control-variate
# agreement of tests/test_agreement_cv.py (a 2 % global error seen in every configuration).


def test_light_seeds_are_stored_eye_first_in_the_camera_path_conventions(tmp_path):
    """A recorded light seed of the mirror scene: camera, floor (D), mirror (S), light (L end vertex), the
    camera vertex's ns the unit direction to x1, wo conventions (INSIDE clear), raster point = x1's
    projection, header energy = the seed's W; and the β / count heatmaps of the variance pool."""
    from pyrender_pmc import layout
    res = 16
    sc = mirror_scene(res)
    ds = DeviceScene(sc, pp.device.get_context(), resolution=(res, res), max_segments=3)
    drv = PMCERE(ds, PMCSettings(population=64, regeneration="caustics", n_caustics=4096, pt_classes=()), seed=2)
    drv.caustics_pool.weighting.w_L = 0.25
    b = drv.caustics_pool.draw(drv.draw_context())
    n = min(b.n, 64)
    b.record(np.arange(n), np.arange(n), np.full(n, 0.25))
    drv.population.sync()
    h = drv.population.headers()[:n]
    v = np.empty(drv.population.P * drv.maxv, layout.PATH_VERTEX)
    drv.population.cl.enqueue_copy(drv.population.queue, v, drv.population.verts)
    drv.population.sync()
    v = v.reshape(drv.population.P, drv.maxv)[:n]
    np.testing.assert_allclose(h["energy"], b.W[:n], rtol=1e-5)
    assert np.all(h["n_vertices"] == 4) and np.all(h["pool"] == constants.POOL_CAUSTICS) and np.all(h["R"] == 0.25)
    assert np.all(h["path_class"] == constants.PATH_CLASS_CAUSTIC)
    np.testing.assert_allclose(np.stack([h["pixel_x"], h["pixel_y"]], -1), b.positions[:n])
    assert np.all(v[:, 0]["flags"] == 1)                                   # VTX_CAMERA
    assert np.all(v[:, 1]["flags"] == 2)                                   # floor: D, outside
    assert np.all(v[:, 2]["flags"] & 4) and not np.any(v[:, 2]["flags"] & 16)  # mirror: S, reflected
    assert np.all(v[:, 3]["flags"] == (8 | 2)) and np.all(v[:, 3]["light"] >= 0)
    d = v[:, 1]["p"][:, :3] - v[:, 0]["p"][:, :3]
    np.testing.assert_allclose(v[:, 0]["ns"][:, :3], d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-5)
    assert np.allclose(v[:, 1]["p"][:, 1], 0, atol=1e-4) and np.allclose(v[:, 2]["p"][:, 1], 3.0, atol=1e-4)
    # chains run on them (the caustics perturbation moves E D S L)
    r = pp.render(sc, method="pmc-er-e", resolution=(res, res), seed=1, population=256, mutations=4, S=1,
                  regeneration="caustics", n_caustics=4096, pt_classes=())
    assert r.stats["caustic_tried"] > 0 and r.stats["pools"]["caustics"]["seeds_kept"] > 0


def test_variance_pool_maps_are_written(tmp_path):
    rng = np.random.default_rng(3)
    track, mean, _ = _synthetic_track(rng)
    pool = VariancePixelPool(1, 100)
    pool.plan(rng, track, mean.shape)
    paths = pool.save_maps(tmp_path / "v")
    assert sorted(p.name for p in paths) == ["v_beta.exr", "v_beta.png", "v_counts.exr", "v_counts.png"]
    np.testing.assert_allclose(pp.read_image(tmp_path / "v_counts.exr")[..., 0], pool.counts)


# ---- outputs: the β map, the seed counts and the caustics pool's yield ------------------------------

def test_render_result_carries_the_maps(tmp_path):
    """stats["maps"]: HxW β (the variance pool's last draw), seeds per pixel (all pools, all iterations),
    kept light seeds per pixel; the caustics pool's yield; pyrender_pmc.maps.save_maps writes them."""
    from pyrender_pmc.maps import save_maps
    res = 16
    sc = mirror_scene(res)
    r = pp.render(sc, method="pmc-er-e", resolution=(res, res), seed=1, population=256, mutations=4, S=2,
                  regeneration="variance+caustics", n_variance=512, n_caustics=4096, pt_classes=(),
                  caustic_weights="balance", variance_cap=0)   # uncapped: all 512 extra positions are placed
    m, st = r.stats["maps"], r.stats
    assert set(m) == {"beta", "seed_counts", "caustic_seeds"}
    assert all(np.shape(a) == (res, res) for a in m.values())
    cs = st["pools"]["caustics"]
    assert m["seed_counts"].sum() == st["seeds_traced"] == 2 * (res * res + 512) + cs["seeds_kept"]
    assert m["caustic_seeds"].sum() == cs["seeds_kept"] > 0
    assert cs["yield"] == pytest.approx(cs["seeds_kept"] / cs["light_paths"])
    assert np.all(m["beta"] >= 0) and m["beta"].max() > 0
    # the eye positions: N_uniform + N_variance(i,j) per pixel per iteration
    assert np.all(m["seed_counts"] - m["caustic_seeds"] >= 2)
    paths = save_maps(m, tmp_path / "img")
    assert sorted(p.name for p in paths) == sorted(f"img_{n}.{e}" for n in ("beta", "seeds", "caustic_seeds")
                                                   for e in ("exr", "png"))
    np.testing.assert_allclose(pp.read_image(tmp_path / "img_seeds.exr")[..., 0], m["seed_counts"])
    np.testing.assert_allclose(pp.read_image(tmp_path / "img_beta.exr")[..., 0], m["beta"], rtol=1e-6)
    # stratified pool: seed counts, no β
    r2 = pp.render(sc, method="pmc-er-e", resolution=(res, res), seed=1, population=256, mutations=4, S=1,
                   pt_classes=())
    assert set(r2.stats["maps"]) == {"seed_counts"} and np.all(r2.stats["maps"]["seed_counts"] == 1)


def test_cli_save_maps(tmp_path, cbox_path):
    import subprocess
    import sys
    out = tmp_path / "cb"
    cmd = [sys.executable, "-m", "pyrender_pmc.cli", "render", str(cbox_path), "-o", str(out), "-q",
           "--method", "pmc-er-e", "--resolution", "8x8", "--S", "1", "--population", "128", "--mutations", "2",
           "--regeneration", "variance", "--n-variance", "64"]
    p = subprocess.run(cmd + ["--save-maps"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    for n in ("cb.exr", "cb.png", "cb_beta.exr", "cb_beta.png", "cb_seeds.exr", "cb_seeds.png"):
        assert (tmp_path / n).is_file(), n
    seeds = pp.read_image(tmp_path / "cb_seeds.exr")[..., 0]
    assert seeds.shape == (8, 8) and seeds.sum() == 64 + 64 and seeds.min() >= 1
    p = subprocess.run([sys.executable, "-m", "pyrender_pmc.cli", "render", str(cbox_path), "-o",
                        str(tmp_path / "pt"), "-q", "--spp", "1", "--resolution", "8x8", "--save-maps"],
                       capture_output=True, text=True)
    assert p.returncode != 0 and "--save-maps" in p.stderr

# The dragon: tests/test_agreement_cv.py (variance+caustics in CI, variance and caustics slow).
