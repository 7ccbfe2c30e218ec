"""A new regeneration pool drops in as a new file (docs/pmc.md, issue 17): a pool defined here, in the test
file alone, renders through ``PMCERE(..., pools=[...])`` with no change of the driver. It is a pixel pool
with its own weights — a checkerboard of 3 N_uniform positions in the "black" pixels and N_uniform in the
"white" ones, R = N_uniform / count — so its seeds are used only if the driver traces them, and weighted
right only if their R reaches the image: with R = 1 (the planted mis-weighting) the black pixels are 3x
too bright, and without its seeds the image is black."""
import math

import numpy as np
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings
from pyrender_pmc.integrators.pmc import constants
from pyrender_pmc.integrators.pmc.pools import Pool, pixel_seed_batch, stratified_positions
from pyrender_pmc.scene.device import DeviceScene

from pmc_probes import seed_only_iteration_images

RES = 32
N_UNIFORM = 4


class CheckerPixelPool(Pool):
    """Test-only: 3 N_uniform positions in pixels with (x + y) odd, N_uniform elsewhere, R = N_uniform /
    count (so R sums to N_uniform over every pixel); ``weighted=False`` plants R = 1."""
    name = "checker"
    pool_id = constants.POOL_PIXEL

    def __init__(self, n_uniform, weighted=True):
        self.n_uniform, self.weighted = int(n_uniform), weighted
        self.drawn = 0

    def counts(self, width, height):
        y, x = np.mgrid[:height, :width]
        return np.where((x + y) % 2 == 1, 3 * self.n_uniform, self.n_uniform)

    def draw(self, ctx):
        counts = self.counts(ctx.width, ctx.height)
        pos = stratified_positions(ctx.rng, ctx.width, ctx.height, counts.ravel())
        c = counts[np.floor(pos[:, 1]).astype(np.int64), np.floor(pos[:, 0]).astype(np.int64)]
        R = self.n_uniform / c if self.weighted else np.ones(c.size)
        self.drawn += pos.shape[0]
        return pixel_seed_batch(ctx, self.pool_id, pos, R.astype(np.float32), info={"pool": self.name})

    def eye_positions_per_pixel(self, n_pixels):
        return 2 * self.n_uniform

    def stats(self):
        return {"positions": self.drawn}


@pytest.fixture(scope="module")
def cbox_ds_ref(cbox_path):
    from test_cbox_reference import load_reference
    ref, _, _ = load_reference()
    f = ref.shape[0] // RES
    ds = DeviceScene(pp.load_scene(cbox_path), pp.device.get_context(), resolution=(RES, RES))
    return ds, ref.reshape(RES, f, RES, f, 3).mean(axis=(1, 3))


def lum(a):
    return a[..., :3] @ np.array([0.212671, 0.715160, 0.072169])


def seed_only_images(ds, pool, iterations, seed=3):
    """Per outer iteration, the image the pool's seeds estimate (every seed paid f R at its raster point,
    plus the pt classes): the expectation of the chains' deposits."""
    d = PMCERE(ds, PMCSettings(population=64, n_uniform=N_UNIFORM), seed=seed, pools=[pool])
    return seed_only_iteration_images(d, iterations), d


def assert_checker_agrees(imgs, ref):
    """t-tests over the iterations: the mean luminance of the black and of the white pixels against the
    reference's (Bonferroni over the two)."""
    y, x = np.mgrid[:RES, :RES]
    crit = stats.t.isf(1e-4 / 2, len(imgs) - 1)
    for name, sel in (("black", (x + y) % 2 == 1), ("white", (x + y) % 2 == 0)):
        m = lum(imgs)[:, sel].mean(axis=1)
        t = (m.mean() - lum(ref)[sel].mean()) / (m.std(ddof=1) / math.sqrt(len(m)))
        assert abs(t) < crit, f"{name} pixels: t = {t:.1f} (seeds {m.mean():.4f}, reference {lum(ref)[sel].mean():.4f})"


def test_a_test_only_pool_estimates_the_image(cbox_ds_ref):
    """The pool's seed measure equals the image, in the pixels it over-samples and the others; with its
    R planted to 1 the over-sampled pixels fail. Sensitivity: at 24 iterations the standard error of each
    region's mean is 1.2 % (black) and 1.0 % (white) of it (seed 3), so an error of 6 % in either region's
    weights fails (|t| > 4.1); the planted R = 1 gives t = 57 in the black pixels."""
    ds, ref = cbox_ds_ref
    imgs, d = seed_only_images(ds, CheckerPixelPool(N_UNIFORM), 24)
    assert d.pools[0].drawn == d.stats["seeds_traced"] == 24 * 2 * N_UNIFORM * RES * RES
    assert_checker_agrees(imgs, ref)
    bad, _ = seed_only_images(ds, CheckerPixelPool(N_UNIFORM, weighted=False), 24)
    with pytest.raises(AssertionError, match="black pixels"):
        assert_checker_agrees(bad, ref)


def test_a_test_only_pool_runs_chains(cbox_ds_ref):
    """Chains start from the pool's seeds and conserve their weighted energy: every seed is run or paid,
    per seed the deposits equal W R (z-test: a driver that dropped the pool's R, depositing W, fails with
    R = 1/3 on half of the seeds), the seed map is the pool's counts, and its statistics are reported."""
    ds, _ = cbox_ds_ref
    pool = CheckerPixelPool(N_UNIFORM)
    p = PMCERE(ds, PMCSettings(population=256, mutations=4, S=2, n_uniform=N_UNIFORM, adapt_alpha="off"), seed=9,
               pools=[pool])
    p.run()
    st = p.stats
    counts = pool.counts(RES, RES)
    assert st["seeds_started"] + st["seeds_flushed"] == st["seeds_traced"] == 2 * counts.sum()
    assert st["chains"] > 0 and st["pools"] == {"checker": {"positions": 2 * counts.sum()}}
    np.testing.assert_array_equal(st["maps"]["seed_counts"], 2 * counts)
    rec = p.seed_records()
    assert len(rec) == st["seeds_started"]
    diff = rec[:, 1] - rec[:, 0]
    assert abs(diff.sum() / math.sqrt((diff ** 2).sum())) < 4.0
    owed_unweighted = np.concatenate([b.W for b in p.batches])   # what an R-dropping driver would deposit
    assert rec[:, 1].sum() < 0.8 * owed_unweighted.sum()
    assert st["R_range"] == [pytest.approx(1 / 3), 1.0]
    img = p.image() * p.iterations * N_UNIFORM   # image(): divided by n_uniform x iterations
    total = st["energy_deposited"] + st["energy_split"] + st["energy_flushed"]
    assert lum(img).sum() == pytest.approx(total, rel=3e-3)
