"""Small helpers for tests that call probe kernels (kernels/testing/*.cl)."""
from __future__ import annotations

import numpy as np


class Probe:
    """A built probe program on a device context: upload arrays, run a kernel, read its output."""

    def __init__(self, ctx, kernel_file: str = "testing/sampling_probe.cl", defines=None):
        from ..program import get_program
        self.ctx, self.q = ctx, ctx.queue
        self.prg = get_program(ctx, kernel_file, defines)

    def buf(self, a):
        import pyopencl as cl
        mf = cl.mem_flags
        return cl.Buffer(self.ctx.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    def run(self, name, n, out_shape, out_dtype, *args):
        """Launch kernel `name` over n items with `args` plus an output buffer appended; returns the output.
        The argument buffers stay referenced until the blocking read-back (PoCL frees released buffers at once)."""
        import pyopencl as cl
        out = np.empty(out_shape, out_dtype)
        ob = cl.Buffer(self.ctx.context, cl.mem_flags.WRITE_ONLY, out.nbytes)
        self.prg.kernel(name)(self.q, (n,), None, *args, ob)
        cl.enqueue_copy(self.q, out, ob)
        return out


def f4(v):
    """A cl float4 scalar argument from up to 4 numbers."""
    import pyopencl as cl
    v = list(np.asarray(v, dtype=np.float64).reshape(-1)) + [0.0] * 4
    return cl.cltypes.make_float4(*v[:4])


def as_f4_array(v):
    """(n, k <= 4) -> (n, 4) float32, zero-padded."""
    v = np.atleast_2d(np.asarray(v, dtype=np.float32))
    out = np.zeros((v.shape[0], 4), np.float32)
    out[:, : v.shape[1]] = v
    return out
