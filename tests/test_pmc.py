"""PMC-ER-E (method="pmc-er-e") as a whole: energy conservation, agreement with the path-traced
reference on the Cornell box, reproducibility, statistics and options."""
import math

import numpy as np
import pytest

import pyrender_pmc as pp
from pyrender_pmc.errors import PyrenderPMCError

from test_cbox_reference import load_reference
from pyrender_pmc.testing.agreement import agrees, power

SMALL = dict(population=1024, mutations=8, S=2)
AGREE = dict(population=256, mutations=8, S=12)  # T = 10 steps per pool: chains live out their schedule


@pytest.fixture(scope="module")
def cbox(cbox_path):
    return pp.load_scene(cbox_path)


def lum(img):
    return 0.212671 * img[..., 0] + 0.715160 * img[..., 1] + 0.072169 * img[..., 2]


def test_energy_deposited_equals_energy_seeded(cbox):
    """Per seed, E[deposited | seed energy W] = W (docs/pmc.md); the per-seed differences are independent,
    so their sum over seeds divided by its estimated standard deviation is a z-score."""
    from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings
    from pyrender_pmc.scene.device import DeviceScene
    ds = DeviceScene(cbox, pp.get_context(), resolution=(32, 32))
    p = PMCERE(ds, PMCSettings(**SMALL), seed=77)
    p.run()
    rec = p.seed_records()
    assert len(rec) == p.stats["seeds_traced"] == p.stats["seeds_started"]  # every seed ran and finished
    diff = rec[:, 1] - rec[:, 0]
    z = diff.sum() / math.sqrt((diff ** 2).sum())
    assert abs(z) < 4.0, f"deposited - seeded = {diff.sum():.3f} (z = {z:.2f})"
    assert np.isclose(rec[:, 1].sum(), p.stats["energy_deposited"], rtol=1e-4)
    # and the splat film holds exactly what was deposited (luminance) plus the path-traced split classes
    img = p.image() * (p.iterations * p.settings.n_uniform)
    assert np.isclose(lum(img).sum(), rec[:, 1].sum() + p.stats["energy_split"], rtol=2e-3)


CAUSTIC = (29, 31, 20, 25)  # rows 236-250, cols 164-196 at 256x256 -> 29-31, 20-25 at 32x32


def _agreement_images(cbox, seeds=8, **opts):
    res = 32
    ref, _, _ = load_reference()
    f = ref.shape[0] // res
    ref = ref.reshape(res, f, res, f, 3).mean(axis=(1, 3))  # box filter: the same pixels at 32x32
    imgs = np.array([pp.render(cbox, method="pmc-er-e", resolution=(res, res), seed=s, **{**AGREE, **opts}).image
                     for s in range(200, 200 + seeds)])
    return imgs, ref


def _assert_agrees(imgs, ref):
    ok, d = agrees(imgs, ref, crop=CAUSTIC)
    assert ok, d


# The agreement with the reference at CI budget, for E and its variants (lens-only, caustic-only, all
# paths, the acceptance rule, preset best), lives in tests/test_agreement_cv.py: its control variate sees
# a 2 % global error at a fifth of the cost of the plain images' statistic below.


@pytest.mark.slow
def test_cornell_box_agrees_long(cbox):
    """32 seeds x S = 60: detects a ~1 % global bias (checked) and ~12 % in the caustic crop."""
    imgs, ref = _agreement_images(cbox, seeds=32, S=60)
    _assert_agrees(imgs, ref)
    assert power(imgs, ref, 0.99) and power(imgs, ref, 1.01)


def test_same_seed_same_image_up_to_summation_order(cbox):
    a = pp.render(cbox, method="pmc-er-e", resolution=(24, 24), seed=5, population=256, mutations=4)
    b = pp.render(cbox, method="pmc-er-e", resolution=(24, 24), seed=5, population=256, mutations=4)
    c = pp.render(cbox, method="pmc-er-e", resolution=(24, 24), seed=6, population=256, mutations=4)
    np.testing.assert_allclose(a.image, b.image, rtol=1e-4, atol=1e-6)  # atomics: order of float adds
    assert a.stats["mutations_accepted"] == b.stats["mutations_accepted"]
    assert np.abs(a.image - c.image).max() > 1e-3


def test_statistics_and_alpha(cbox):
    r = pp.render(cbox, method="pmc-er-e", resolution=(24, 24), seed=1, population=256, mutations=4, S=1)
    s = r.stats
    for k in ("mutations_tried", "mutations_accepted", "lens_tried", "lens_accepted", "not_perturbable",
              "energy_seeded", "energy_deposited", "alpha_trajectory", "per_component", "E_mean", "e_d"):
        assert k in s
    assert 0 < s["lens_accepted"] <= s["lens_tried"] <= s["mutations_tried"]
    assert 0 < s["caustic_accepted"] <= s["caustic_tried"] <= s["mutations_tried"]
    assert s["lens_tried"] + s["caustic_tried"] + s["not_perturbable"] == s["mutations_tried"]
    alpha = np.array(s["alpha_trajectory"])
    assert np.allclose(alpha.sum(axis=1), 1) and alpha.min() >= 0.05 - 1e-9
    assert set(s["seconds"]) >= {"prepass", "seeding", "mutation", "render"}
    # exact mode: α frozen after a pilot
    r2 = pp.render(cbox, method="pmc-er-e", resolution=(24, 24), seed=1, population=256, mutations=4, S=1,
                   adapt_alpha="pilot")
    a2 = np.array(r2.stats["alpha_trajectory"])
    assert np.allclose(a2, a2[0]) and np.allclose(a2[0], r2.stats["pilot_alpha"])


def test_bad_options(cbox):
    with pytest.raises(PyrenderPMCError, match="unknown option"):
        pp.render(cbox, method="pmc-er-e", populaton=10)
    with pytest.raises(PyrenderPMCError, match="lens"):
        pp.render(cbox, method="pmc-er-e", lens="newest")
    with pytest.raises(PyrenderPMCError, match="eliminate"):
        pp.render(cbox, method="pmc-er-e", eliminate=1.5)
    with pytest.raises(PyrenderPMCError, match="unknown option"):
        pp.render(cbox, method="pt", population=10)
