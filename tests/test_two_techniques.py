"""Two-technique consistency of the caustic class 𝒞 (issue 22 item 3; docs/regeneration.md).

The caustics pool shares 𝒞 between two techniques: eye seeds (camera paths; their kept candidate is in 𝒞
per its signature's verdict bit) and light seeds (light subpaths connected to the camera). With constant
or per-path weights w_E + w_L = 1 the combination is unbiased only if each technique *alone* estimates the
same 𝒞 image. Here, in the box's caustic crop at 32x32 (the agreement tests' crop), the 𝒞 image is estimated
by eye paths alone (w_E = 1: positions uniform in the crop's pixels, f·[kept ∈ 𝒞]) and by light paths alone
(w_L = 1: every kept caustic connection splatted at its raster point, scaled 1/N_L), in independent batches,
and the two crop means are compared by a Welch two-sample t — the crop mean of 𝒞 only, not of the pixel.

Sensitivity (asserted on the same batches): a relative difference of 2 % between the techniques in either
sign is rejected; a planted 4 % error of the light seeds' energies (the kind of constant light-side error
that the agreement runs see only through their power checks) fails the test.
"""
import math

import numpy as np
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings, constants
from pyrender_pmc.integrators.pmc.pools import in_caustic_class
from pyrender_pmc.integrators.pmc.pools.base import SeedTracer
from pyrender_pmc.perception import LUMINANCE_WEIGHTS
from pyrender_pmc.scene.device import DeviceScene

REPO_BOX = "scenes/cornell-box/cornell-box.json"
RES = (32, 32)
EYE_BATCHES, EYE_PER_PIXEL = 40, 16384     # eye paths per crop pixel per batch (cheap, heavy-tailed)
LIGHT_BATCHES, LIGHT_PATHS = 10, 400_000   # light subpaths per batch (costly, precise)
T_ALPHA = 1e-4                             # two-sided
DETECT = 0.02                              # the relative difference the same batches must reject


@pytest.fixture(scope="module")
def box():
    from pathlib import Path
    sc = pp.load_scene(Path(__file__).resolve().parents[1] / REPO_BOX)
    x0, y0, x1, y1 = sc.caustic_crop_at(RES)
    ds = DeviceScene(sc, pp.get_context(), resolution=RES)
    return ds, (x0, y0, x1, y1)


def _driver(ds, seed):
    # a caustics-pool driver only for its seed kernels (SeedTracer); no render is run
    return PMCERE(ds, PMCSettings(population=64, regeneration="caustics", n_caustics=1), seed=seed)


def eye_crop_means(ds, crop, seed=41):
    """Per batch, the crop's mean 𝒞 luminance from eye paths alone: EYE_PER_PIXEL positions uniform in each
    crop pixel, each contributing lum(f) when its kept candidate is in 𝒞."""
    x0, y0, x1, y1 = crop
    d = _driver(ds, seed)
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[y0:y1, x0:x1]
    n_pix = xs.size
    out = []
    for _ in range(EYE_BATCHES):
        px = np.repeat(xs.ravel(), EYE_PER_PIXEL) + rng.random(n_pix * EYE_PER_PIXEL)
        py = np.repeat(ys.ravel(), EYE_PER_PIXEL) + rng.random(n_pix * EYE_PER_PIXEL)
        pos = np.stack([px, py], -1).astype(np.float32)
        n = pos.shape[0]
        eye = d.tracer.trace_eye(pos, d.new_path_ids(n), np.ones(n, np.float32), constants.POOL_PIXEL)
        lum = eye.f[:, :3].astype(np.float64) @ np.asarray(LUMINANCE_WEIGHTS)
        out.append(float(np.where(in_caustic_class(eye.signature), lum, 0.0).mean()))
    return np.array(out)


def light_crop_means(ds, crop, seed=43, batches=None):
    """Per batch, the crop's mean 𝒞 luminance from light paths alone: LIGHT_PATHS light subpaths, each kept
    caustic connection's energy (scaled 1/N_L: the batch estimates the 𝒞 image) summed over the crop."""
    x0, y0, x1, y1 = crop
    d = _driver(ds, seed)
    n_pix = (x1 - x0) * (y1 - y0)
    out = []
    for _ in range(batches or LIGHT_BATCHES):
        light = d.tracer.trace_light(d.new_path_ids(LIGHT_PATHS), 1.0 / LIGHT_PATHS)
        p = light.positions
        inside = (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1) & (light.W > 0)
        lum = light.f[:, :3].astype(np.float64) @ np.asarray(LUMINANCE_WEIGHTS)
        out.append(float(lum[inside].sum() / n_pix))
    return np.array(out)


def welch(a, b):
    """t of mean(a) - mean(b) and its Welch–Satterthwaite dof."""
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    return t, dof


def consistent(eye, light):
    t, dof = welch(eye, light)
    return abs(t) < stats.t.isf(T_ALPHA / 2, dof), t


@pytest.fixture(scope="module")
def batches(box):
    ds, crop = box
    return eye_crop_means(ds, crop), light_crop_means(ds, crop)


@pytest.mark.statistical
def test_eye_and_light_seeds_estimate_the_same_caustic_class(batches):
    eye, light = batches
    assert eye.mean() > 0 and light.mean() > 0, "no caustic-class energy in the crop"
    ok, t = consistent(eye, light)
    rse = math.sqrt(eye.var(ddof=1) / eye.size + light.var(ddof=1) / light.size) / light.mean()
    print(f"eye {eye.mean():.5f}, light {light.mean():.5f}, t = {t:+.2f}, rse of the difference {rse:.2%}")
    assert ok, f"eye-only and light-only 𝒞 estimates differ in the crop: t = {t:+.2f} (rse {rse:.2%})"
    for sign in (-1, 1):   # the sensitivity, on the same batches
        assert not consistent(eye, light * (1 + sign * DETECT))[0], f"a {sign * DETECT:+.0%} difference not seen"


@pytest.mark.statistical
def test_a_planted_light_seed_error_fails(box, batches, monkeypatch):
    """Planted: the light seeds' energies 4 % too large (a monkeypatch of the seed tracer's light side)."""
    ds, crop = box
    real = SeedTracer.trace_light

    def planted(self, ids, scale):
        return real(self, ids, 1.04 * scale)

    monkeypatch.setattr(SeedTracer, "trace_light", planted)
    eye, _ = batches
    ok, t = consistent(eye, light_crop_means(ds, crop, seed=47, batches=4))
    assert not ok, f"a 4 % light-seed error was not seen (t = {t:+.2f})"
