"""Peer test, part 2: our path tracer against Mitsuba 3's ``path`` on the two other scenes of issue 3.

* ``cornell-box-specular.pbrt`` (shared pbrt-v4 scene, imported with our pbrt importer): glass sphere,
  near-mirror silver block (GGX alpha 0.05), left-handed pbrt camera (``CameraDesc.handedness ==
  "left"``, exported to Mitsuba as ``look_at(...) @ scale(-1, 1, 1)``), max_segments 6 (maxdepth 5).
* ``scenes/dragon/dragon.json``: 100k-triangle glass dragon with smooth shading normals over a grey
  floor, one small (2 x 2) area light of radiance 625 behind the head: camera -> glass -> ... -> light paths are only
  found by BSDF sampling, so the glass and the caustic are heavy-tailed.

Same statistics as ``tests/test_peer_mitsuba.py`` (helpers imported from it): K seeds of each renderer;
per block the two-sample Hotelling T^2 of the block means (the dragon scene is grey, R = G = B exactly
in both renderers, so one channel: T^2 = Welch t^2 with F(1, 2K - 2)), mapped to chi^2 and summed,
p > 1e-3; whole-image and region Welch tests, two-sided p > 1e-3 each; power: our images x 1.05
(= the light x 1.05) and our images mirrored left-right must give p < 1e-6.

Regions: the caustic under the glass sphere (bright floor pixels under the sphere's image in a separate
pilot render of ours, as in the Cornell-box test); for the dragon, the pixels whose primary ray hits
the glass, and the floor under the head (the head's shadow and caustic: the scene's
``benchmark.caustic_crop``, scenes/dragon/README.md, scaled to the test resolution, glass pixels removed). Primary-hit masks come from a
ray cast through the pixel centres (Mitsuba's ``ray_intersect``: geometry only, not the compared images).

Sizes (2 shared cores; the file runs in about 1.5 min on llvm_ad_rgb, 2.2 min on scalar_rgb): pbrt box
64^2, K = 16 x 256 spp ("full" budget, JIT variants) or 128 spp ("small", the default on scalar_rgb),
8x8 blocks; dragon 32x24, K = 24 x 2048 (full) or 1024 (small) spp, 4x4 blocks.

Power (``test_smallest_bias_detected``: the smallest light scale f, f and 1/f, rejected at p < 1e-6 by
the block chi^2), measured on the small budget (scalar_rgb, 2026-12-16): pbrt box 1.5 % (1 %: p = 2e-4),
dragon 1.5 % (p = 3e-14; 1 %: p = 1e-5 — measured in a clean CI clone, 2026-12-16 17:58, with the
dragon's current 2 x 2 light; an earlier 1 % claim did not hold there); the full budget has twice the
samples (not measured here: no libLLVM 19 on this machine), its claims are the small budget's. Region tests are weaker:
standard errors of the means ~4 % (pbrt caustic, dragon glass) to ~5 % (under the head) at the small
budget, so a region bias alone would need ~15-20 % to fail them. The dragon's per-seed block means are averages of
16 x 2048 samples; null splits (Mitsuba vs Mitsuba and ours vs ours, 300 random 16/16 splits of 32
seeds, 4x4 blocks) rejected 2-5 % at 5 % and 0.3-2.3 % at 1 %, so the normal approximation holds.

Run: ``python -m pytest -m peer tests/test_peer_mitsuba_scenes.py -s`` (prints the statistics).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
scipy_stats = pytest.importorskip("scipy.stats")

from test_peer_mitsuba import (ALPHA, block_means, hotelling_q, peer_budget, region_test,  # noqa: E402
                               smallest_detected, welch_z)

pytestmark = [pytest.mark.peer, pytest.mark.statistical]

REPO = Path(__file__).resolve().parents[1]
PBRT_SPECULAR = REPO.parent / "shared/scenes/pbrt/cornell-box/cornell-box-specular.pbrt"
DRAGON = REPO / "scenes" / "dragon" / "dragon.json"
DRAGON_MESH = REPO / "scenes" / "dragon" / "stanford_dragon_100k.ply"
PILOT_SEED = 10_000
POWER_P = 1e-6

# name: (path, (W, H), block, K, {budget: spp}, grey); budgets as in test_peer_mitsuba.peer_budget
CONFIG = {
    "cbox-specular": (PBRT_SPECULAR, (64, 64), 8, 16, {"full": 256, "small": 128}, False),
    "dragon": (DRAGON, (32, 24), 4, 24, {"full": 2048, "small": 1024}, True),
}
# smallest light scale (and inverse) rejected at p < 1e-6 by the block chi^2, per scene and budget
DETECTED = {"cbox-specular": {"full": 1.015, "small": 1.015}, "dragon": {"full": 1.015, "small": 1.015}}


def chi2_blocks(ours, ref, block):
    """chi^2 over blocks (Hotelling per block, channels of the arrays given); (chi2, dof, p, Welch z)."""
    A, B = block_means(ours, block), block_means(ref, block)
    q = hotelling_q(A, B)
    chi2 = float(np.sum(q))
    dof = int(q.size * A.shape[-1])
    return chi2, dof, float(scipy_stats.chi2.sf(chi2, dof)), welch_z(A, B)[0]


def delta_transmission_mask(ms, w, h):
    """(h, w) bool: the primary ray through each pixel centre hits a dielectric (delta transmission)."""
    sensor = ms.sensors()[0]
    if mi.variant().startswith("scalar"):  # one ray at a time
        glass = [sh for sh in ms.shapes() if mi.has_flag(sh.bsdf().flags(), mi.BSDFFlags.DeltaTransmission)]
        hit = np.zeros((h, w), bool)
        for j in range(h):
            for i in range(w):
                ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f((i + 0.5) / w, (j + 0.5) / h),
                                           mi.Point2f(0.5, 0.5))
                si = ms.ray_intersect(ray)
                hit[j, i] = bool(si.is_valid()) and any(si.shape == sh for sh in glass)
        return hit
    y, x = np.mgrid[0:h, 0:w]
    pos = mi.Point2f(((x + 0.5) / w).ravel().astype(np.float32), ((y + 0.5) / h).ravel().astype(np.float32))
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    si = ms.ray_intersect(ray)
    hit = np.zeros(w * h, bool)
    for sh in ms.shapes():
        if mi.has_flag(sh.bsdf().flags(), mi.BSDFFlags.DeltaTransmission):
            hit |= np.array(si.shape == mi.ShapePtr(sh), dtype=bool)
    return hit.reshape(h, w)


def _render_both(scene, res, k, spp, variant):
    import pyrender_pmc
    from pyrender_pmc.interop import mitsuba as pm
    ours = np.stack([pyrender_pmc.render(scene, spp=spp, resolution=res, seed=1 + i).image
                     for i in range(k)])
    ms = pm.load(scene, resolution=res, spp=spp, variant=variant)
    ref = np.stack([pm.render(ms, spp=spp, seed=1 + i) for i in range(k)])
    return ours, ref, ms


@pytest.fixture(scope="module", params=list(CONFIG))
def renders(request, mitsuba_variant):
    import pyrender_pmc
    name = request.param
    path, res, block, k, spp, grey = CONFIG[name]
    budget = peer_budget(mitsuba_variant)
    spp = spp[budget]
    if not path.exists():
        pytest.skip(f"{path} not present (shared pbrt data beside the repository)")
    if name == "dragon" and not DRAGON_MESH.exists():
        pytest.fail(f"{DRAGON_MESH} missing: it is part of the repository (scenes/dragon)")
    scene = pyrender_pmc.load_scene(path)
    ours, ref, ms = _render_both(scene, res, k, spp, mitsuba_variant)
    w, h = res
    glass = delta_transmission_mask(ms, w, h)
    regions = {"image": np.ones((h, w), bool)}
    if name == "cbox-specular":
        # caustic: bright floor pixels below the sphere's image, chosen in a pilot render of ours
        pilot = pyrender_pmc.render(scene, spp=spp, resolution=res, seed=PILOT_SEED).image
        lum = pilot.mean(axis=2)
        rows, cols = np.nonzero(glass)
        win = np.zeros_like(glass)
        win[rows.max() + 1:, max(cols.min() - 4, 0):cols.max() + 5] = True
        win &= ~glass
        regions["caustic"] = win & (lum > 2.0 * np.median(lum[win]))
    else:
        y, x = np.mgrid[0:h, 0:w]
        s = w / 320.0
        regions["glass"] = glass
        x0, y0, x1, y1 = scene.caustic_crop_at((w, h))      # the scene's benchmark.caustic_crop
        regions["under-head"] = (x >= x0) & (x < x1) & (y >= y0) & (y < y1) & ~glass
    if grey:
        for img in (ours, ref):
            assert np.allclose(img[..., 0], img[..., 1]) and np.allclose(img[..., 0], img[..., 2])
        ours, ref = ours[..., :1], ref[..., :1]
    return dict(name=name, scene=scene, ours=ours, ref=ref, block=block, k=k, spp=spp, res=res,
                regions=regions, variant=mi.variant(), budget=budget)


@pytest.fixture(autouse=True)
def _record_variant(request, renders):
    """The variant and budget each test ran with, in the junit report (checked by test_peer_mitsuba_scalar)."""
    request.node.user_properties.append(("mitsuba_variant", renders["variant"]))
    request.node.user_properties.append(("peer_budget", renders["budget"]))


def test_handedness(renders):
    """Both renderers show the same orientation (their mean images agree far better than mirrored), and the
    pbrt box shows its red wall (x ~ 550) on the right, as pbrt renders it."""
    a, b = renders["ours"].mean(0), renders["ref"].mean(0)
    same = np.abs(a - b).mean()
    mirrored = np.abs(a - b[:, ::-1]).mean()
    assert same < 0.5 * mirrored, (same, mirrored)
    if renders["name"] != "cbox-specular":
        return  # the dragon has no coloured left/right marker; the comparison above covers it
    assert renders["scene"].camera.handedness == "left"
    w = renders["res"][0]
    for img in (renders["ours"].mean(0), renders["ref"].mean(0)):
        left, right = img[:, :w // 8].mean((0, 1)), img[:, -w // 8:].mean((0, 1))
        assert right[0] > 2 * right[1] and left[1] > 2 * left[0]


def test_matches_mitsuba(renders):
    ours, ref, block = renders["ours"], renders["ref"], renders["block"]
    chi2, dof, p, z = chi2_blocks(ours, ref, block)
    w, h = renders["res"]
    msg = [f"{renders['name']}: variant {renders['variant']} ({renders['budget']} budget), K={renders['k']} seeds x {renders['spp']} spp, "
           f"{w}x{h}, {block}x{block} blocks",
           f"blocks: chi2={chi2:.1f} dof={dof} chi2/dof={chi2 / dof:.3f} p={p:.3g} "
           f"max|z|={np.abs(z).max():.2f} (negative z: {np.count_nonzero(z < 0)} of {z.size})"]
    results = {}
    for rname, m in renders["regions"].items():
        assert m.sum() >= 4, f"{rname}: region not found ({m.sum()} px)"
        a, b, rel, zz, pp = results[rname] = region_test(ours, ref, m)
        msg.append(f"{rname} ({m.sum()} px): ours {np.round(a, 5)} mitsuba {np.round(b, 5)} "
                   f"rel {np.round(rel, 4)} z {np.round(zz, 2)} p {np.array2string(pp, precision=3)}")
    text = "\n".join(msg)
    print(text)
    assert p > ALPHA, text
    for rname, r in results.items():
        assert np.all(r[4] > ALPHA), f"{rname}\n{text}"


def test_smallest_bias_detected(renders):
    """The power claim of the module docstring, measured on these very images."""
    f, ps = smallest_detected(renders["ours"], renders["ref"],
                              lambda a, b: chi2_blocks(a, b, renders["block"]))
    print(f"{renders['name']} {renders['budget']} budget: smallest detected light scale {f}; "
          + " ".join(f"{k}:{v:.2g}" for k, v in ps.items()))
    assert f is not None and f <= DETECTED[renders["name"]][renders["budget"]], (f, ps)


@pytest.mark.parametrize("wrong", ["light_x1.05", "mirrored"])
def test_statistic_rejects_wrong_images(renders, wrong):
    ours, ref = renders["ours"], renders["ref"]
    bad = ours * 1.05 if wrong == "light_x1.05" else ours[:, :, ::-1]
    chi2, dof, p, _ = chi2_blocks(bad, ref, renders["block"])
    print(f"{renders['name']} {wrong}: chi2={chi2:.1f} dof={dof} p={p:.3g}")
    assert p < POWER_P
