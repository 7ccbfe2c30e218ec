"""The stratified pixel pool (PMC-ER-E's regeneration, the paper's "pixel positions from stratification"):
N_uniform jittered positions per pixel per outer iteration, each seed with R = 1."""
from __future__ import annotations

import math

import numpy as np

from .. import constants
from .base import Pool, pixel_seed_batch


def stratified_positions(rng, width: int, height: int, counts) -> np.ndarray:
    """counts[i] positions jittered inside pixel i (row-major), stratified on a g x g grid when counts[i]
    is a square g^2, else uniform; returned pixel by pixel (callers permute)."""
    counts = np.asarray(counts, np.int64).ravel()
    out = []
    pix = np.arange(counts.size)
    for n in np.unique(counts):
        if n <= 0:
            continue
        sel = pix[counts == n]
        ys, xs = np.divmod(sel, width)
        g = int(round(math.sqrt(n)))
        if g * g == n:
            sy, sx = np.divmod(np.arange(n), g)
            jx = (sx[None, :] + rng.random((sel.size, n))) / g
            jy = (sy[None, :] + rng.random((sel.size, n))) / g
        else:
            jx = rng.random((sel.size, n))
            jy = rng.random((sel.size, n))
        p = np.stack([xs[:, None] + jx, ys[:, None] + jy], axis=-1).astype(np.float32)
        # float32 rounding must not push a position onto the next pixel (x + 0.99999999 rounds to x + 1):
        # clamp against the pixel's own upper edge
        top = np.stack([np.broadcast_to(xs[:, None] + 1, (sel.size, n)),
                        np.broadcast_to(ys[:, None] + 1, (sel.size, n))], axis=-1).astype(np.float32)
        out.append(np.minimum(p, np.nextafter(top, np.float32(0))).reshape(-1, 2))
    if not out:
        return np.zeros((0, 2), np.float32)
    return np.concatenate(out)


class StratifiedPixelPool(Pool):
    name = "stratified"
    pool_id = constants.POOL_PIXEL

    def __init__(self, n_uniform: int):
        self.n_uniform = int(n_uniform)
        self.drawn = 0

    def plan(self, rng, track, shape):
        """(counts, R) per pixel: n_uniform positions everywhere, R = 1 (the variance pool's interface)."""
        return np.full(shape, self.n_uniform, np.int64), np.ones(shape)

    def draw(self, ctx):
        pos = stratified_positions(ctx.rng, ctx.width, ctx.height, np.full(ctx.n_pixels, self.n_uniform))
        self.drawn += pos.shape[0]
        return pixel_seed_batch(ctx, self.pool_id, pos, np.ones(pos.shape[0], np.float32), info={"pool": self.name})

    def eye_positions_per_pixel(self, n_pixels):
        return self.n_uniform

    def stats(self):
        return {"positions": self.drawn}
