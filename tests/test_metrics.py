"""pyrender_pmc.metrics (tvi, Err, relMSE, Eff, crops, the reference-noise refusal), the resumable reference
store (pyrender_pmc.reference), the scene files' caustic crops, and the arithmetic of the paper's Table 1.

Expected values are computed by hand from the formulas in metrics.py's docstrings (shown beside each)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pyrender_pmc import metrics as M
from pyrender_pmc import reference as R
from pyrender_pmc.errors import PyrenderPMCError, SceneError


# ------------------------------------------------------------------------------------------------ tvi

@pytest.mark.parametrize("L, expected", [
    (1e-3, 10 ** -0.72),                 # log10 L = -3 <= -2.6: floor, 0.190546
    (1.0, 0.39130152713),                # 10^(0.65^2.7 - 0.72)
    (10.0, 1.07190247889),               # 10^(0.899^2.7 - 0.72)
    (100.0, 5.55904257270),              # 10^(2 - 1.255) (Weber branch)
])
def test_tvi_photopic_values(L, expected):
    assert M.tvi(L) == pytest.approx(expected, rel=1e-9)
    assert M.tvi(L, "photopic") == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("L, expected", [
    (1e-5, 10 ** -2.86),                 # log10 L = -5 <= -3.94: floor, 1.38038e-3
    (1e-2, 0.00547234347362),            # 10^(0.79^2.18 - 2.86)
    (1.0, 10 ** -0.395),                 # 10^(0 - 0.395) = 0.402717
])
def test_tvi_scotopic_values(L, expected):
    assert M.tvi(L, "scotopic") == pytest.approx(expected, rel=1e-9)


def _step(f, t):
    """log10 tvi just above minus just below the breakpoint log10 L = t."""
    return float(np.log10(f(10 ** (t + 1e-10))) - np.log10(f(10 ** (t - 1e-10))))


def test_tvi_breakpoints_continuity():
    # The floors join the middle branches to 1e-6 decades ((0.0026)^2.7 and (0.0043)^2.18 are ~1e-7, 7e-6)
    assert abs(_step(M.tvi_photopic, -2.6)) < 2e-7
    assert abs(_step(M.tvi_scotopic, -3.94)) < 1e-5
    # The published fits step by 0.648138 - 0.645 = 0.003138 decades at log10 L = 1.9 (photopic) and by
    # -1.835 - (-1.823013) = -0.011987 at -1.44 (scotopic): continuity only to the coefficients' precision
    assert _step(M.tvi_photopic, 1.9) == pytest.approx(0.645 - 0.6481375, abs=1e-6)
    assert _step(M.tvi_scotopic, -1.44) == pytest.approx(-1.835 - (-1.8230126), abs=1e-6)
    # Hoberock's combined curve switches where the two branches cross: continuous there
    assert abs(_step(M.tvi_combined, -0.0184)) < 1e-6


def test_tvi_combined_is_lower_envelope_and_monotone():
    L = 10 ** np.linspace(-6, 4, 20001)
    assert np.allclose(M.tvi(L, "combined"), np.minimum(M.tvi_photopic(L), M.tvi_scotopic(L)), rtol=0, atol=0)
    t = np.log10(L)
    steps = {"photopic": [1.9], "scotopic": [-1.44], "combined": [-1.44, 1.9]}
    for b in M.TVI_BRANCHES:
        v = M.tvi(L, b)
        # non-decreasing except for the published steps down at the breakpoints (photopic 1.9, scotopic -1.44;
        # the combined curve uses the scotopic branch at -1.44 and the photopic one at 1.9)
        down = np.flatnonzero(np.diff(np.log10(v)) < 0)
        assert len(down) == len(steps[b]), b
        assert np.allclose(t[down], steps[b], atol=1e-3), (b, t[down])
    assert M.tvi(0.0) == pytest.approx(10 ** -0.72)          # L <= 0: the floor
    with pytest.raises(ValueError, match="unknown branch"):
        M.tvi(1.0, "mesopic")


# ---------------------------------------------------------------------------------------- Err / relMSE

def _grey(*values):
    """1xN grey image (luminance weights sum to 1, so Y = value)."""
    return np.array([[[v, v, v] for v in values]], np.float64)


def test_luminance_weights_sum_to_one():
    assert sum(M.LUMINANCE_WEIGHTS) == pytest.approx(1.0, abs=1e-12)
    assert M.luminance(np.array([[[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]]))[0].tolist() == \
        pytest.approx(list(M.LUMINANCE_WEIGHTS))


def test_perceptual_error_hand_computed():
    ref, img = _grey(1.0, 0.1), _grey(1.1, 0.12)
    # s = 10: pixel 1 (10*0.1 / tvi(10))^2 = (1/1.0719025)^2 = 0.870341, pixel 2 (0.2 / tvi(1))^2 = 0.261238
    assert M.perceptual_error(img, ref, display_scale=10.0) == pytest.approx((0.870341013 + 0.261238334) / 2, rel=1e-7)
    assert M.perceptual_error_map(img, ref, 10.0)[0].tolist() == pytest.approx([0.870341013, 0.261238334], rel=1e-7)
    assert M.perceptual_error(ref, ref, display_scale=10.0) == 0.0
    # scale-free in the Weber range (log10 s*Y_ref >= 1.9): ratio 0.1 / 10^-1.255 squared
    big = M.perceptual_error(_grey(110.0), _grey(100.0), display_scale=1.0)
    assert big == pytest.approx((10.0 / 10 ** (2 - 1.255)) ** 2, rel=1e-9)
    assert M.perceptual_error(_grey(1100.0), _grey(1000.0), display_scale=0.1) == pytest.approx(big, rel=1e-9)


def test_display_scale_from_reference():
    ref = _grey(*range(101))                 # Y = 0..100: 99th percentile = 99 exactly
    assert M.display_scale_from_reference(ref) == pytest.approx(100.0 / 99.0)
    assert M.display_scale_from_reference(ref, white=50.0, percentile=50.0) == pytest.approx(1.0)
    # the default display scale of perceptual_error is derived from the reference, never the image
    img = ref * 1.1
    assert M.perceptual_error(img, ref) == pytest.approx(M.perceptual_error(img, ref, display_scale=100 / 99))
    with pytest.raises(ValueError, match="percentile"):
        M.display_scale_from_reference(_grey(0.0, 0.0))


def test_rel_mse_hand_computed():
    # per channel (I-R)^2/(R^2+0.01): 0.01/1.01 and 0.0004/0.02; grey: all channels equal
    assert M.rel_mse(_grey(1.1, 0.12), _grey(1.0, 0.1)) == pytest.approx((0.01 / 1.01 + 0.02) / 2, rel=1e-9)
    # colour: channels averaged: ((1-0)^2/0.01 + 0 + 0) / 3
    assert M.rel_mse(np.array([[[1.0, 0.0, 0.0]]]), np.zeros((1, 1, 3))) == pytest.approx(100.0 / 3)


def test_crop():
    ref = np.full((3, 4, 3), 1.0)
    img = ref.copy()
    img[1:3, 2:4] = 1.1                       # error only in columns 2..3, rows 1..2
    e = M.perceptual_error_map(img, ref, 10.0)
    assert M.perceptual_error(img, ref, 10.0, crop=(2, 1, 4, 3)) == pytest.approx(e[1:3, 2:4].mean())
    assert M.perceptual_error(img, ref, 10.0, crop=(2, 1, 4, 3)) == pytest.approx(0.870341013, rel=1e-7)
    assert M.perceptual_error(img, ref, 10.0, crop=(0, 0, 2, 3)) == 0.0
    assert M.perceptual_error(img, ref, 10.0) == pytest.approx(0.870341013 * 4 / 12, rel=1e-7)
    assert M.rel_mse(img, ref, crop=(2, 1, 4, 3)) == pytest.approx(0.01 / 1.01)
    for bad in [(0, 0, 5, 3), (2, 2, 2, 3), (-1, 0, 2, 2), (0, 0, 1.5, 2), (0, 0, 1)]:
        with pytest.raises(ValueError, match="crop"):
            M.perceptual_error(img, ref, 10.0, crop=bad)
    assert M.scale_crop((10, 20, 31, 41), (100, 100), (50, 200)) == (5, 40, 16, 82)   # outward rounding


def test_inputs_checked():
    with pytest.raises(ValueError, match="non-finite"):
        M.perceptual_error(_grey(np.nan), _grey(1.0), 1.0)
    with pytest.raises(ValueError, match="reference is"):
        M.rel_mse(_grey(1.0, 1.0), _grey(1.0))
    with pytest.raises(ValueError, match="display_scale"):
        M.perceptual_error(_grey(1.0), _grey(1.0), display_scale=-1)


def test_efficiency():
    assert M.efficiency(4769.1, 0.0267) == pytest.approx(1 / (4769.1 * 0.0267))
    for bad in [(0, 1), (1, 0), (1, math.inf)]:
        with pytest.raises(ValueError):
            M.efficiency(*bad)


# ------------------------------------------------------------------------- the paper's Table 1 arithmetic

# (scene, method, Time (s), Err, Eff) as printed in Table 1 of the paper
TABLE1 = [
    ("Box", "E", 4769.1, "0.0267", "7.85e-3"), ("Box", "E+Lens", 4683.1, "0.0207", "1.03e-2"),
    ("Box", "E+Reg", 5366.3, "0.0135", "1.38e-2"), ("Box", "E+Lens+Reg", 5266.4, "0.0113", "1.68e-2"),
    ("Dragon", "E", 13081.3, "3.09", "2.47e-5"), ("Dragon", "E+Lens", 12640.4, "1", "7.91e-5"),
    ("Dragon", "E+Reg", 14296.7, "0.985", "7.10e-5"), ("Dragon", "E+Lens+Reg", 14097.7, "0.164", "4.33e-4"),
    ("Room", "E", 96575.1, "0.0274", "3.78e-4"), ("Room", "E+Lens", 95812.1, "0.0208", "6.91e-4"),
    ("Room", "E+Reg", 98158.9, "0.0105", "9.70e-4"), ("Room", "E+Lens+Reg", 98032.5, "0.00569", "1.52e-3"),
]


def _half_ulp(text: str) -> float:
    """Half a unit in the last printed digit of a number as printed ('0.0267' -> 5e-5, '1' -> 0.5)."""
    mant = text.split("e")[0]
    exp = int(text.split("e")[1]) if "e" in text else 0
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    return 0.5 * 10.0 ** (exp - decimals)


def _consistent(t, err_s, eff_s) -> bool:
    """Is there an Err within its printed rounding such that 1/(Time x Err) rounds to the printed Eff?"""
    err, eff = float(err_s), float(eff_s)
    lo, hi = 1 / (t * (err + _half_ulp(err_s))), 1 / (t * (err - _half_ulp(err_s)))
    return lo <= eff + _half_ulp(eff_s) and hi >= eff - _half_ulp(eff_s)


def test_paper_first_row():
    eff = M.efficiency(4769.1, 0.0267)
    assert f"{eff:.2e}" == "7.85e-03"
    assert eff == pytest.approx(7.8534e-3, rel=1e-4)


def test_paper_eff_identity_rows():
    bad = [(s, m, round(1 / (t * float(e)), 7), float(f)) for s, m, t, e, f in TABLE1 if not _consistent(t, e, f)]
    # 10 rows satisfy Eff = 1/(Time x Err) to the printed precision; Room E+Lens and Room E+Lens+Reg do not:
    # 1/(95812.1 x 0.0208) = 5.018e-4 against the printed 6.91e-4 (ratio 0.726), and
    # 1/(98032.5 x 0.00569) = 1.793e-3 against the printed 1.52e-3 (ratio 1.179)
    assert [(s, m) for s, m, *_ in bad] == [("Room", "E+Lens"), ("Room", "E+Lens+Reg")]
    assert bad[0][2] == pytest.approx(5.018e-4, rel=1e-3) and bad[1][2] == pytest.approx(1.793e-3, rel=1e-3)
    assert bad[0][2] / bad[0][3] == pytest.approx(0.726, abs=1e-3)
    assert bad[1][2] / bad[1][3] == pytest.approx(1.179, abs=1e-3)


def test_paper_ratios_come_from_the_eff_column():
    eff = {(s, m): float(f) for s, m, _t, _e, f in TABLE1}
    te = {(s, m): 1 / (t * float(e)) for s, m, t, e, _f in TABLE1}
    quoted = {"E+Lens": (1.31, 3.2, 1.82), "E+Reg": (1.76, 2.87, 2.56), "E+Lens+Reg": (2.14, 17.53, 4.02)}
    for m, ratios in quoted.items():
        for scene, q in zip(("Box", "Dragon", "Room"), ratios):
            r = eff[(scene, m)] / eff[(scene, "E")]
            # the text's ratios are Eff-column ratios, truncated or rounded to the digits quoted
            # (Room: 6.91/3.78 = 1.828 -> "1.82", 9.70/3.78 = 2.566 -> "2.56")
            assert q - 1e-9 <= r + 0.005 and r < q + 0.01, (scene, m, r, q)
    # with Time x Err instead, the two inconsistent Room rows would give 1.33 and 4.74
    assert te[("Room", "E+Lens")] / te[("Room", "E")] == pytest.approx(1.328, abs=1e-3)
    assert te[("Room", "E+Lens+Reg")] / te[("Room", "E")] == pytest.approx(4.744, abs=1e-3)


# ------------------------------------------------------------------------------- reference noise check

def test_reference_noise_err_hand_computed():
    ref = _grey(1.0, 0.1)
    var = _grey(1e-4, 4e-6)                   # sigma 0.01 and 0.002 in every channel: Var(Y) bound = sigma^2
    # s = 10: (10^2 * 1e-4) / tvi(10)^2 = 0.01/1.148975 and (100 * 4e-6) / tvi(1)^2 = 4e-4/0.153117
    want = (0.01 / 1.0719025 ** 2 + 4e-4 / 0.39130153 ** 2) / 2
    assert M.reference_noise_err(ref, var, display_scale=10.0) == pytest.approx(want, rel=1e-6)
    assert M.reference_noise_err(ref, var, metric="relmse") == pytest.approx((1e-4 / 1.01 + 4e-6 / 0.02) / 2)
    # per-channel sigmas (0.03, 0, 0): Var(Y) bound (0.212671 * 0.03)^2
    v = M.luminance_variance_bound(np.array([[[9e-4, 0.0, 0.0]]]))
    assert v[0, 0] == pytest.approx((0.212671 * 0.03) ** 2)


def test_reference_noise_refusal():
    ref, var = _grey(1.0, 0.1), _grey(1e-4, 4e-6)
    noise = M.reference_noise_err(ref, var, display_scale=10.0)          # 0.0109896...
    assert M.reference_noise_ok(ref, var, 10.01 * noise, display_scale=10.0) is True   # 9.99 % < 10 %
    with pytest.raises(M.ReferenceNoiseError, match=r"reference too noisy.*limit 10%.*longer"):
        M.reference_noise_ok(ref, var, 9.99 * noise, display_scale=10.0)            # 10.01 %
    with pytest.raises(M.ReferenceNoiseError, match="in crop"):
        M.reference_noise_ok(ref, var, 2 * noise, display_scale=10.0, crop=(0, 0, 2, 1))
    assert M.reference_noise_ok(ref, var, 2 * noise, fraction=0.6, display_scale=10.0)
    with pytest.raises(ValueError, match="NaN"):
        M.reference_noise_ok(ref, np.full_like(ref, np.nan), 1.0, display_scale=10.0)


# -------------------------------------------------------------------------- resumable reference store

@pytest.fixture(scope="module")
def tiny_cbox(ctx, cbox_path):
    from pyrender_pmc.scene.device import DeviceScene
    from pyrender_pmc.scene.loader import load_scene
    return DeviceScene(load_scene(cbox_path), ctx, resolution=(16, 16))


def _run(ds, seed, spp, chunk):
    st = R.new_state(ds.width, ds.height, {"scene": "cbox", "resolution": [ds.width, ds.height]})
    return R.render_run(st, ds, seed, spp=spp, chunk=chunk)


def test_reference_merge(tiny_cbox, tmp_path):
    ds = tiny_cbox
    a, b = _run(ds, 1, 6, 4), _run(ds, 2, 6, 6)           # two half-runs (a in chunks of 4 + 2)
    m = R.merge(a, b)
    assert m.spp == 12 and m.seeds() == [1, 2] and [r["spp"] for r in m.meta["runs"]] == [6, 6]
    assert np.array_equal(m.mean(), (a.sum + b.sum) / 12)          # the combined estimator, exactly
    n = 12
    assert np.allclose(m.variance(), np.maximum((a.sum2 + b.sum2) / n - m.mean() ** 2, 0) / (n - 1), rtol=0, atol=0)
    # chunking a seed's run continues its sample sequence: 4 + 2 spp == one 6 spp film (float32 rounding)
    a1 = _run(ds, 1, 6, 6)
    assert np.allclose(a.sum, a1.sum, rtol=1e-5, atol=1e-6)
    # the merged reference is a statistically valid 12 spp estimate: compared with an independent 12 spp run
    # (seed 3) the per-channel image means agree within 4 standard errors
    c = _run(ds, 3, 12, 12)
    se = np.sqrt(m.variance().sum((0, 1)) + c.variance().sum((0, 1))) / (16 * 16)
    assert np.all(np.abs(m.mean().mean((0, 1)) - c.mean().mean((0, 1))) < 4 * se)
    # resuming through the files gives the same as merging in memory
    R.write_state(tmp_path / "r", a)
    st = R.read_state(tmp_path / "r")
    R.render_run(st, ds, 2, spp=6, chunk=6)
    assert st.spp == 12 and np.array_equal(st.sum, m.sum) and np.array_equal(st.sum2, m.sum2)
    R.write_state(tmp_path / "r", st)
    ref = M.load_reference(tmp_path / "r.npz")
    assert ref.spp == 12 and np.array_equal(ref.image, m.mean()) and np.array_equal(ref.variance, m.variance())
    assert ref.meta["spp"] == 12 and [r["seed"] for r in ref.meta["runs"]] == [1, 2]


def test_reference_seed_and_scene_checks(tiny_cbox, tmp_path):
    a = _run(tiny_cbox, 1, 2, 2)
    with pytest.raises(PyrenderPMCError, match="seed 1 was already used"):
        R.render_run(a, tiny_cbox, 1, spp=2)
    with pytest.raises(PyrenderPMCError, match="share seed"):
        R.merge(a, _run(tiny_cbox, 1, 2, 2))
    with pytest.raises(PyrenderPMCError, match="'scene_sha256'"):
        R.check_compatible(R.ReferenceState(a.sum, a.sum2, 2, 0, {"scene_sha256": "x"}), {"scene_sha256": "y"}, "f.json")
    R.write_state(tmp_path / "r", a)
    (tmp_path / "r.json").write_text('{"spp": 3}')
    with pytest.raises(PyrenderPMCError, match="out of step"):
        M.load_reference(tmp_path / "r")
    with pytest.raises(PyrenderPMCError, match="missing"):
        M.load_reference(tmp_path / "nothing.exr")


def test_crop_reference_is_the_whole_images_crop_and_pools(tiny_cbox, tmp_path):
    """A window reference renders exactly the samples a whole-image run of the same seed has there (the
    stream is keyed by the pixel's index in the whole image), in any chunking; pool_references gives the
    estimator of the pooled samples in the window and the whole image's values elsewhere; a window that is
    not inside the image, shared seeds, or a different scene are errors."""
    ds = tiny_cbox
    win = [3, 5, 11, 9]
    meta = {"scene": "cbox", "resolution": [16, 16], "window": win}
    c = R.render_run(R.new_state(16, 16, meta), ds, 4, spp=6, chunk=4)        # chunks of 4 + 2
    assert c.sum.shape == (4, 8, 3)
    w = _run(ds, 4, 6, 6)
    assert np.allclose(c.sum, w.sum[5:9, 3:11], rtol=1e-5, atol=1e-6)
    assert np.allclose(c.sum2, w.sum2[5:9, 3:11], rtol=1e-5, atol=1e-6)
    with pytest.raises(PyrenderPMCError, match="different sizes"):
        R.merge(c, _run(ds, 5, 2, 2))                                          # a crop and a whole image
    other = R.render_run(R.new_state(16, 16, {**meta, "window": [4, 5, 12, 9]}), ds, 5, spp=2)
    with pytest.raises(PyrenderPMCError, match="'window'"):
        R.merge(c, other)                                                      # two crops, other windows
    R.write_state(tmp_path / "crop", c)
    crop = M.load_reference(tmp_path / "crop")
    assert crop.window == tuple(win) and crop.image.shape == (4, 8, 3)
    a = _run(ds, 1, 10, 10)
    R.write_state(tmp_path / "whole", a)
    whole = M.load_reference(tmp_path / "whole")
    assert whole.window is None
    p = M.pool_references(whole, crop)
    # the pooled window equals one reference of both runs' samples (the merge of the two states there)
    both = R.ReferenceState(a.sum[5:9, 3:11] + c.sum, a.sum2[5:9, 3:11] + c.sum2, 16, 0, {})
    assert np.allclose(p.image[5:9, 3:11], both.mean(), rtol=1e-12, atol=0)
    assert np.allclose(p.variance[5:9, 3:11], both.variance(), rtol=1e-9, atol=1e-15)
    outside = np.ones((16, 16), bool)
    outside[5:9, 3:11] = False
    assert np.array_equal(p.image[outside], whole.image[outside])
    assert np.array_equal(p.variance[outside], whole.variance[outside])
    assert p.meta["pooled_window_spp"] == 16 and p.spp == 10
    with pytest.raises(PyrenderPMCError, match="share seed"):
        M.pool_references(M.Reference(whole.image, whole.variance, 10, {"runs": [{"seed": 4}]}), crop)
    with pytest.raises(PyrenderPMCError, match="must be a crop reference"):
        M.pool_references(whole, whole)
    with pytest.raises(PyrenderPMCError, match="'scene_sha256'"):
        M.pool_references(M.Reference(whole.image, whole.variance, 10, {"scene_sha256": "x"}),
                          M.Reference(crop.image, crop.variance, 6, {**crop.meta, "scene_sha256": "y"}))
    with pytest.raises(PyrenderPMCError, match="not a non-empty rectangle"):
        R.new_state(16, 16, {**meta, "window": [3, 5, 17, 9]})


def test_load_reference_exr_pair():
    """The stored test reference (tests/make_reference.py's EXR pair) loads too."""
    from pathlib import Path
    ref = M.load_reference(Path(__file__).parent / "references" / "cbox_pt_256")
    assert ref.spp == 2048 and ref.image.shape == (256, 256, 3) and ref.variance.shape == (256, 256, 3)


def _store(folder, name, w, h, spp, window=None, scene="scenes/x/x.json"):
    """A stored reference (no rendering): every sample 1, so the mean is 1 and the variance 0."""
    meta = {"scene": scene, "resolution": [w, h], **({"window": window} if window else {})}
    st = R.new_state(w, h, meta)
    st.sum += spp
    st.sum2 += spp
    st.spp = spp
    R.write_state(folder / name, st, images=False)
    return folder / name


def test_window_reference_is_never_taken_for_a_whole_image_one(tmp_path):
    """Issue 17's regression at its source: a window reference (its record's 'resolution' is the whole
    image's, and it holds more spp) states its window when loaded, is refused by the whole-image loader and
    left out of whole-image listings; a record whose arrays are not what it says is refused at load."""
    whole_p = _store(tmp_path, "x_8", 8, 6, 4)
    crop_p = _store(tmp_path, "x_8_caustic_crop", 8, 6, 1000, window=[2, 1, 5, 4])
    crop = R.load_reference(crop_p)
    assert crop.window == (2, 1, 5, 4) and crop.image.shape == (3, 3, 3) and crop.image_resolution == (8, 6)
    assert crop.covers() == "window (2, 1, 5, 4) of the 8x6 image"
    whole = R.load_whole_image_reference(whole_p)
    assert whole.window is None and whole.image_resolution == (8, 6) and whole.covers() == "the whole 8x6 image"
    assert R.load_window_reference(crop_p).window == crop.window
    with pytest.raises(PyrenderPMCError, match=r"x_8_caustic_crop.npz: a window reference \(field 'window'"):
        R.load_whole_image_reference(crop_p)
    with pytest.raises(PyrenderPMCError, match="a whole-image reference"):
        R.load_window_reference(whole_p)
    names = lambda **kw: [r.stem.name for r in R.stored_references(tmp_path, **kw)]  # noqa: E731
    assert names(scene_file="scenes/x/x.json", whole_image=True) == ["x_8"]
    assert names(scene_file="x.json", whole_image=False) == ["x_8_caustic_crop"]
    assert names() == ["x_8", "x_8_caustic_crop"] and names(scene_file="other.json") == []
    assert R.stored_references(tmp_path, whole_image=False)[0].window == (2, 1, 5, 4)
    assert R.pool_references(whole, crop).image.shape == (6, 8, 3)          # pooling keeps working
    # records out of step with their arrays
    rec = json.loads(crop_p.with_suffix(".json").read_text())
    crop_p.with_suffix(".json").write_text(json.dumps({k: v for k, v in rec.items() if k != "window"}))
    with pytest.raises(PyrenderPMCError, match=r"field 'resolution' is \[8, 6\] but the arrays are 3x3"):
        R.load_reference(crop_p)
    rec = json.loads(whole_p.with_suffix(".json").read_text())
    whole_p.with_suffix(".json").write_text(json.dumps({**rec, "window": [0, 0, 4, 4]}))
    with pytest.raises(PyrenderPMCError, match=r"field 'window' \[0, 0, 4, 4\] is 4x4 pixels but the arrays are 8x6"):
        R.load_reference(whole_p)


def test_stored_window_references_state_their_window():
    """The committed references: every one with a 'window' in its record loads as a window reference whose
    arrays are the window (never the whole image), is named as one, and is refused by the whole-image
    loader; every other one loads as a whole image of its record's resolution."""
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    found = {True: 0, False: 0}
    for folder in (repo / "benchmarks" / "references", repo / "tests" / "references"):
        for rec in R.stored_references(folder):
            ref = R.load_reference(rec.stem)
            assert ref.window == rec.window and ref.image_resolution == rec.resolution, rec
            found[rec.window is None] += 1
            if rec.window is None:
                assert ref.image.shape[:2] == rec.resolution[::-1]
                continue
            x0, y0, x1, y1 = rec.window
            assert ref.image.shape[:2] == (y1 - y0, x1 - x0) and ("crop" in rec.stem.name or "window" in rec.stem.name)
            with pytest.raises(PyrenderPMCError, match="a window reference"):
                R.load_whole_image_reference(rec.stem)
    assert found[True] >= 3 and found[False] >= 2, found


def test_metrics_reexports_and_perception_is_the_bottom_layer():
    """metrics keeps luminance / tvi / the reference loaders as the same objects (callers outside metrics
    import them from there); perception imports nothing of the package (issue 17 item 5)."""
    import ast
    from pathlib import Path
    from pyrender_pmc import perception as P
    assert M.tvi is P.tvi and M.luminance is P.luminance and M.LUMINANCE_WEIGHTS is P.LUMINANCE_WEIGHTS
    assert M.luminance_variance_bound is P.luminance_variance_bound and M.TVI_BRANCHES is P.TVI_BRANCHES
    assert M.load_reference is R.load_reference and M.pool_references is R.pool_references
    assert M.Reference is R.Reference
    tree = ast.parse(Path(P.__file__).read_text())
    imported = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m.startswith("pyrender_pmc") or not m or m.startswith(".")], imported
    assert {n.level for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} <= {0}


# ----------------------------------------------------------------------------------- caustic crops

def test_scene_caustic_crops():
    import json
    import warnings
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    want = {"scenes/cornell-box/cornell-box.json": (144, 224, 212, 252),
            "scenes/dragon/dragon.json": (144, 150, 240, 220),
            "scenes/room/room.pbrt": (150, 96, 206, 136)}
    from pyrender_pmc.scene.loader import load_scene
    for p, crop in want.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if p.endswith(".pbrt"):
                s = load_scene(repo / p)
            else:
                d = json.loads((repo / p).read_text())
                d.pop("asset_paths", None)
                d["shapes"] = [x for x in d["shapes"] if x["type"] != "mesh"]   # no mesh needed for the field
                s = load_scene(d)
        assert s.caustic_crop == crop, p
        w, h = s.camera.width, s.camera.height
        assert s.caustic_crop_at((w, h)) == crop
        assert s.caustic_crop_at((2 * w, 2 * h)) == tuple(2 * v for v in crop)


def test_benchmark_field_validation():
    from pyrender_pmc.scene.loader import load_scene
    base = {"camera": {"origin": [0, 0, -5], "target": [0, 0, 0], "fov": 40, "resolution": [32, 24]},
            "materials": {"l": {"type": "null"}},
            "shapes": [{"type": "quad", "material": "l", "emission": 1,
                        "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]}]}
    assert load_scene(base).caustic_crop is None
    assert load_scene({**base, "benchmark": {"caustic_crop": [0, 0, 32, 24]}}).caustic_crop == (0, 0, 32, 24)
    for bad, msg in [({"caustic_crop": [0, 0, 33, 24]}, "outside the 32x24"),
                     ({"caustic_crop": [4, 4, 4, 8]}, "empty"),
                     ({"caustic_crop": [0, 0, 8]}, r"\[x0, y0, x1, y1\]"),
                     ({"caustic_crop": [0, 0, 8.5, 8]}, "caustic_crop\\[2\\]"),
                     ({"caustic_crops": [0, 0, 8, 8]}, "did you mean 'caustic_crop'")]:
        with pytest.raises(SceneError, match=msg) as e:
            load_scene({**base, "benchmark": bad})
        assert "<dict>" in str(e.value) and "benchmark" in str(e.value)
