"""Splat film: atomic deposits at arbitrary pixels equal a numpy scatter-add; off-image deposits are dropped."""
import numpy as np
import pyopencl as cl

from pyrender_pmc.program import get_program


def test_splat_film_matches_scatter_add(ctx):
    rng = np.random.default_rng(7)
    W, H, n = 37, 23, 200_000
    rec = np.zeros((n, 4), np.float32)
    rec[:, 0] = rng.uniform(-3, W + 3, n)
    rec[:, 1] = rng.uniform(-3, H + 3, n)
    rec[:, 2] = rng.integers(1, 8, n).astype(np.float32) / 8.0  # exactly representable: order-independent sums
    film = np.zeros((H * W, 4), np.float32)
    mf = cl.mem_flags
    fb = cl.Buffer(ctx.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=film)
    rb = cl.Buffer(ctx.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=rec)
    get_program(ctx, "testing/film_probe.cl").splat_records(ctx.queue, (n,), None, fb, np.int32(W), np.int32(H),
                                                          rb, np.int32(n))
    cl.enqueue_copy(ctx.queue, film, fb)
    ix, iy = np.floor(rec[:, 0]).astype(int), np.floor(rec[:, 1]).astype(int)
    ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    ref = np.zeros(H * W)
    np.add.at(ref, iy[ok] * W + ix[ok], rec[ok, 2])
    assert ok.sum() < n  # some deposits fell off the image
    np.testing.assert_array_equal(film[:, 0], ref.astype(np.float32))
    np.testing.assert_array_equal(film[:, 1], 2 * ref.astype(np.float32))
    np.testing.assert_array_equal(film[:, 2], -ref.astype(np.float32))
    assert np.all(film[:, 3] == 0)
