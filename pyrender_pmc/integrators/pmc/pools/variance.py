"""The perceptual-variance pixel pool (the paper's §3.2 "pixel positions from perceptual variance").

At the start of outer iteration s, from the tracking image only (every eye path traced before s: the
energy pre-pass and the seeds of iterations < s):

  I(i,j)   = mean luminance of the pixel's traced paths,
  σ²(i,j)  = their per-path luminance variance (sum lum² / n − I²),
  β(i,j)   = σ²(i,j) / tvi(s_d · I(i,j)),

with tvi Ferwerda's photopic threshold-versus-intensity (cd/m², pyrender_pmc.perception.tvi) and s_d the display scale from radiance to
cd/m² (``settings.display_scale``; default: chosen once, at s = 0 from the pre-pass, so that the pre-pass's
mean luminance maps to 100 cd/m², Hoberock's display maximum). N_variance extra positions are drawn
multinomially ∝ β (uniformly when β vanishes everywhere); pixel (i,j) gets N_uniform + N_variance(i,j)
positions stratified inside it, and every seed of the pixel carries

  R_variance(i,j) = N_uniform / (N_uniform + N_variance(i,j)),

so the sum of R over the pixel's positions is N_uniform whatever N_variance(i,j) is: E[Σ R f] = N_uniform I.
β and the counts depend on iterations before s only (docs/regeneration.md). ``variance_cap`` c > 0 caps
N_variance(i,j) at c · N_uniform (the paper has no cap; one pre-pass firefly otherwise draws a large share
of the pool into one pixel: 16 650 of 153 600 positions on the dragon).
"""
from __future__ import annotations

import numpy as np

from ....perception import tvi
from .. import constants
from .base import Pool, pixel_seed_batch
from .stratified import stratified_positions

DISPLAY_MAX = 100.0   # cd/m^2 the pre-pass's mean luminance maps to by default


def perceptual_variance(track, display_scale):
    """β = σ² / tvi(s_d I) per pixel from a tracking image (Population.tracking()); pixels without a
    traced path get β = 0."""
    n = track["count"]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, track["sum_lum"] / np.maximum(n, 1), 0.0)
        var = np.where(n > 1, track["sum_lum2"] / np.maximum(n, 1) - mean * mean, 0.0)
    var = np.maximum(var, 0.0)
    beta = var / tvi(display_scale * mean)
    beta[~np.isfinite(beta)] = 0.0
    return beta


def variance_counts(rng, beta, n_variance, cap=None):
    """N_variance(i,j) ~ Multinomial(n_variance, β / Σβ) (uniform over pixels when Σβ = 0). With ``cap``,
    no pixel gets more than ``cap`` extra positions: the excess is drawn again, ∝ β, among the pixels below
    the cap, until none is left or every pixel with β > 0 is full (then fewer than n_variance are placed).
    A function of β and the random stream only, so decided before the samples it weights."""
    b = np.asarray(beta, np.float64).ravel()
    tot = b.sum()
    p = b / tot if tot > 0 and np.isfinite(tot) else np.full(b.size, 1.0 / b.size)
    counts = rng.multinomial(int(n_variance), p)
    if cap is not None:
        cap = int(cap)
        while True:
            over = counts > cap
            excess = int((counts[over] - cap).sum())
            if excess == 0:
                break
            counts[over] = cap
            free = (counts < cap) & (p > 0)
            if not free.any():
                break
            p_free = np.where(free, p, 0.0)
            counts += rng.multinomial(excess, p_free / p_free.sum())
    return counts.reshape(np.shape(beta))


class VariancePixelPool(Pool):
    name = "variance"
    pool_id = constants.POOL_PIXEL

    def __init__(self, n_uniform: int, n_variance: int, display_scale=None, cap: int = 0):
        self.n_uniform = int(n_uniform)
        self.n_variance = int(n_variance)
        self.cap = int(cap) * self.n_uniform if cap else None   # extra positions per pixel at most
        self.display_scale = None if display_scale is None else float(display_scale)
        self.beta = None          # β of the last draw (H, W)
        self.counts = None        # positions per pixel of the last draw (H, W)
        self.drawn = 0
        self.R_min, self.R_max = 1.0, 1.0

    def fix_display_scale(self, track):
        if self.display_scale is None:
            n = track["count"].sum()
            mean = track["sum_lum"].sum() / n if n > 0 else 0.0
            self.display_scale = DISPLAY_MAX / mean if mean > 0 else 1.0
        return self.display_scale

    def plan(self, rng, track, shape):
        """(counts, R) per pixel from a tracking image: everything the pool decides before tracing."""
        self.fix_display_scale(track)
        self.beta = perceptual_variance(track, self.display_scale)
        extra = variance_counts(rng, self.beta, self.n_variance, self.cap)
        counts = self.n_uniform + extra
        self.counts = counts
        return counts, self.n_uniform / counts.astype(np.float64)

    def draw(self, ctx):
        counts, Rpix = self.plan(ctx.rng, ctx.tracer.tracking(), (ctx.height, ctx.width))
        pos = stratified_positions(ctx.rng, ctx.width, ctx.height, counts.ravel())
        ix = np.floor(pos[:, 0]).astype(np.int64)
        iy = np.floor(pos[:, 1]).astype(np.int64)
        R = Rpix[iy, ix]
        self.drawn += pos.shape[0]
        self.R_min, self.R_max = min(self.R_min, float(R.min())), max(self.R_max, float(R.max()))
        return pixel_seed_batch(ctx, self.pool_id, pos, R.astype(np.float32), info={"pool": self.name})

    def eye_positions_per_pixel(self, n_pixels):
        return self.n_uniform + self.n_variance / n_pixels

    def stats(self):
        return {"positions": self.drawn, "n_variance": self.n_variance, "display_scale": self.display_scale,
                "R_range": [self.R_min, self.R_max],
                "max_positions_per_pixel": int(self.counts.max()) if self.counts is not None else 0}

    def save_maps(self, prefix):
        """Write the last β map and per-pixel position counts as EXR (linear) and PNG (normalised) heatmaps."""
        from ....imageio import write_image
        out = []
        for name, a in (("beta", self.beta), ("counts", self.counts)):
            if a is None:
                continue
            a = np.asarray(a, np.float32)
            img = np.repeat(a[..., None], 3, axis=-1)
            out.append(write_image(f"{prefix}_{name}.exr", img))
            m = float(a.max())
            out.append(write_image(f"{prefix}_{name}.png", img / m if m > 0 else img))
        return out
