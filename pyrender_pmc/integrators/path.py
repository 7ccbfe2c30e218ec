"""Driver of the path tracer (kernels/integrators/pt.cl): launches, film read-back, statistics."""
from __future__ import annotations

import time

import numpy as np

from ..errors import PyrenderPMCError
from ..program import get_program


def check_window(window, width: int, height: int):
    """(x0, y0, x1, y1) of a pixel window inside a width x height image (None: the whole image); a clear
    error for a window that is empty or not inside the image."""
    if window is None:
        return (0, 0, int(width), int(height))
    try:
        x0, y0, x1, y1 = (int(v) for v in window)
    except (TypeError, ValueError):
        raise PyrenderPMCError(f"window {window!r}: expected four integers x0, y0, x1, y1") from None
    if not (0 <= x0 < x1 <= width and 0 <= y0 < y1 <= height):
        raise PyrenderPMCError(f"window {window!r}: not a non-empty rectangle inside the {width}x{height} image "
                               "(0 <= x0 < x1 <= width, 0 <= y0 < y1 <= height)")
    return (x0, y0, x1, y1)


class PathTracer:
    """Accumulates path-traced samples for every pixel on the device.

    The film keeps, per pixel and channel, the sum and the sum of squares of the per-sample
    radiance estimates (the second moment the variance-driven pixel pool needs), so
    ``mean = sum / n`` and ``var(mean) = (sum2 / n - mean^2) / (n - 1)``.
    """

    def __init__(self, dscene, seed: int = 0, first_sample: int = 0, window=None):
        """``first_sample``: index of this film's first sample in the (seed, pixel) random stream, so a
        later film continues a seed's sequence with new numbers (benchmarks/make_reference.py).
        ``window``: (x0, y0, x1, y1), pixels x0 <= x < x1, y0 <= y < y1 — render that crop alone (its film
        and every array read back are the window's size); the samples are those the whole image has there
        (the random stream is keyed by the pixel's index in the whole image). None: the whole image."""
        import pyopencl as cl
        self.ds = dscene
        self.ctx = dscene.ctx
        self.seed = int(seed) & 0xFFFFFFFF
        self.prg = get_program(self.ctx, "integrators/pt.cl")
        self.kernel = self.prg.kernel("pt_render")
        self.window = check_window(window, self.ds.width, self.ds.height)
        x0, y0, x1, y1 = self.window
        self.shape = (y1 - y0, x1 - x0)
        n = self.shape[0] * self.shape[1]
        self.n_pixels = n
        mf = cl.mem_flags
        self.film_sum = cl.Buffer(self.ctx.context, mf.READ_WRITE, n * 16)
        self.film_sum2 = cl.Buffer(self.ctx.context, mf.READ_WRITE, n * 16)
        self.ray_count = cl.Buffer(self.ctx.context, mf.READ_WRITE, n * 4)
        for b in (self.film_sum, self.film_sum2, self.ray_count):
            cl.enqueue_fill_buffer(self.ctx.queue, b, np.uint32(0), 0, b.size)
        self.samples_per_pixel = 0
        self.first_sample = int(first_sample)
        self.seconds = 0.0
        self._scene_args = self.ds.args()
        self._win_args = (x0, y0, x1 - x0, y1 - y0)

    def run(self, spp: int) -> float:
        """Add ``spp`` samples per pixel (one launch); returns the launch's seconds."""
        t0 = time.perf_counter()
        enqueued = False
        try:
            self.kernel(self.ctx.queue, (self.n_pixels,), None, *self._scene_args,
                        np.uint32(self.seed), np.uint32(self.first_sample + self.samples_per_pixel), np.int32(spp),
                        *(np.int32(v) for v in self._win_args), self.film_sum, self.film_sum2, self.ray_count)
            enqueued = True
            self.ctx.queue.finish()
        except KeyboardInterrupt:
            # Ctrl-C: a launch already enqueued still adds its samples to the film, so wait for it and
            # count them; otherwise the image would be normalised by too few samples
            if enqueued:
                self.ctx.queue.finish()
                self.samples_per_pixel += spp
            raise
        dt = time.perf_counter() - t0
        self.samples_per_pixel += spp
        self.seconds += dt
        return dt

    def _fetch(self):
        """the film as stored: (sum (n, 4), sum of squares (n, 4)) float32 and per-pixel ray counts (n,)"""
        import pyopencl as cl
        n = self.n_pixels
        s = np.empty((n, 4), np.float32)
        s2 = np.empty((n, 4), np.float32)
        rc = np.empty(n, np.uint32)
        cl.enqueue_copy(self.ctx.queue, s, self.film_sum)
        cl.enqueue_copy(self.ctx.queue, s2, self.film_sum2)
        cl.enqueue_copy(self.ctx.queue, rc, self.ray_count)
        return s, s2, rc

    def read_moments(self):
        """(sum HxWx3, sum of squares HxWx3, non-finite sample count, rays) of this film's samples, float64."""
        s, s2, rc = self._fetch()
        shape = (*self.shape, 3)
        return (s[:, :3].astype(np.float64).reshape(shape), s2[:, :3].astype(np.float64).reshape(shape),
                int(s[:, 3].sum()), int(rc.astype(np.uint64).sum()))

    def read(self):
        """(mean image HxWx3, variance of the mean HxWx3, non-finite sample count, rays traced)."""
        s, s2, rc = self._fetch()
        N = max(self.samples_per_pixel, 1)
        mean = s[:, :3] / N
        m2 = s2[:, :3] / N
        var = np.maximum(m2 - mean * mean, 0) / max(N - 1, 1)
        shape = (*self.shape, 3)
        return (mean.reshape(shape).astype(np.float32), var.reshape(shape).astype(np.float32),
                int(s[:, 3].sum()), int(rc.astype(np.uint64).sum()))
