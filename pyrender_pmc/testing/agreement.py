"""The agreement statistic of a renderer's images over independent seeds against a reference (tests).

Per block of pixels, the luminance t-statistic over K seeds is mapped to a normal quantile through the t
distribution (K - 1 degrees of freedom) and the squares are summed into one χ² over blocks; beside it the
whole-image t and the t of a crop (the caustic). ``agrees`` applies the thresholds the tests use
(p > 1e-3 for the χ², |t| < t_{1e-4, K-1} for the whole image and the crop); ``power`` reports whether a
reference scaled by a factor (globally or in the crop only) would be rejected — the tests' stated
sensitivity is checked with it on the same images.
"""
from __future__ import annotations

import math

import numpy as np


def lum(img):
    return 0.212671 * img[..., 0] + 0.715160 * img[..., 1] + 0.072169 * img[..., 2]


def block_statistic(imgs, ref, block=4, crop=None):
    """(χ², its p-value, whole-image t, crop t or None) of images (K, H, W, 3) against ref (H, W, 3)."""
    from scipy import stats
    K, H, W = imgs.shape[:3]
    nb_y, nb_x = H // block, W // block
    b = lum(imgs)[:, :nb_y * block, :nb_x * block].reshape(K, nb_y, block, nb_x, block).mean(axis=(2, 4))
    rb = lum(ref)[:nb_y * block, :nb_x * block].reshape(nb_y, block, nb_x, block).mean(axis=(1, 3))
    sd = b.std(0, ddof=1) / math.sqrt(K)
    t = (b.mean(0) - rb) / np.where(sd > 0, sd, np.inf)
    z = stats.norm.isf(stats.t.sf(t, K - 1))
    chi2 = float((z ** 2).sum())
    whole = lum(imgs).mean(axis=(1, 2))
    tw = (whole.mean() - lum(ref).mean()) / (whole.std(ddof=1) / math.sqrt(K))
    tc = None
    if crop is not None:
        y0, y1, x0, x1 = crop
        c = lum(imgs[:, y0:y1, x0:x1]).mean(axis=(1, 2))
        tc = (c.mean() - lum(ref[y0:y1, x0:x1]).mean()) / (c.std(ddof=1) / math.sqrt(K))
    return chi2, float(stats.chi2.sf(chi2, z.size)), float(tw), tc


def thresholds(K):
    from scipy import stats
    return 1e-3, float(stats.t.isf(1e-4, K - 1))


def agrees(imgs, ref, crop=None, block=4):
    chi2, p, tw, tc = block_statistic(imgs, ref, block, crop)
    p_min, t_max = thresholds(imgs.shape[0])
    ok = p > p_min and abs(tw) < t_max and (tc is None or abs(tc) < t_max)
    return ok, {"chi2": chi2, "p": p, "t_whole": tw, "t_crop": tc}


def scaled_reference(ref, factor, crop=None):
    out = ref.copy()
    if crop is None:
        return out * factor
    y0, y1, x0, x1 = crop
    out[y0:y1, x0:x1] *= factor
    return out


def power(imgs, ref, factor, crop=None, block=4):
    """True when the agreement test rejects the reference scaled by ``factor`` (in the crop only if given)."""
    ok, _ = agrees(imgs, scaled_reference(ref, factor, crop), crop=crop if crop is not None else None, block=block)
    return not ok
