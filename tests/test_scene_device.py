"""Device-side scene functions: light selection by power and uniform area sampling (χ²), pdf_area,
camera_direction / camera_project round trip and the pinhole importance."""
import math

import numpy as np
import pyopencl as cl
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc.program import get_program
from pyrender_pmc.scene.device import DeviceScene


def lights_scene():
    # three emitting triangles of different area and radiance, plus a non-emitting floor
    return {
        "camera": {"origin": [0, 1, -5], "target": [0, 1, 0], "fov": 40, "resolution": [64, 48]},
        "materials": {"m": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"}},
        "shapes": [
            {"type": "quad", "material": "m", "vertices": [[-9, 0, -9], [-9, 0, 9], [9, 0, 9], [9, 0, -9]]},
            {"type": "triangles", "material": "k", "emission": [1, 1, 1],
             "vertices": [[0, 3, 0], [1, 3, 0], [0, 3, 1]], "indices": [[0, 2, 1]]},
            {"type": "triangles", "material": "k", "emission": [4, 2, 1],
             "vertices": [[2, 3, 0], [4, 3, 0], [2, 3, 3]], "indices": [[0, 2, 1]]},
            {"type": "triangles", "material": "k", "emission": [0.5, 0.5, 3],
             "vertices": [[-3, 3, 0], [-2, 3, 0], [-3, 3, 2]], "indices": [[0, 2, 1]]},
        ],
    }


def _run(ctx, ds, kernel, n, *args):
    prg = get_program(ctx, "testing/scene_probe.cl")
    prg.kernel(kernel)(ctx.queue, (n,), None, *ds.args(), *args)
    ctx.queue.finish()


def test_light_sampling_by_power_and_uniform_in_area(ctx):
    sc = pp.load_scene(lights_scene())
    ds = DeviceScene(sc, ctx)
    n = 1_000_000
    mf = cl.mem_flags
    out_b = cl.Buffer(ctx.context, mf.WRITE_ONLY, n * 16)
    idx_b = cl.Buffer(ctx.context, mf.WRITE_ONLY, n * 4)
    _run(ctx, ds, "probe_sample_light", n, np.uint32(7), np.int32(n), out_b, idx_b)
    out = np.empty((n, 4), np.float32)
    idx = np.empty(n, np.int32)
    cl.enqueue_copy(ctx.queue, out, out_b)
    cl.enqueue_copy(ctx.queue, idx, idx_b)
    assert np.all(idx >= 0), "sampling failed, or pdf_area != light_pdf_area"
    L = ds.lights
    lum = L["radiance"][:, 3].astype(np.float64)
    area = L["n"][:, 3].astype(np.float64)
    pmf = area * lum / np.sum(area * lum)
    np.testing.assert_allclose(L["pmf"], pmf, rtol=1e-6)
    # light choice: chi2 against pmf
    counts = np.bincount(idx, minlength=len(L))
    p_choice = stats.chisquare(counts, pmf * n).pvalue
    assert p_choice > 1e-3, (counts, pmf * n)
    # pdf_area is pmf / area
    np.testing.assert_allclose(out[:, 3], (pmf / area)[idx], rtol=1e-5)
    # points lie in their triangle and are uniform in area: chi2 on a barycentric grid
    for j in range(len(L)):
        sel = idx == j
        P = out[sel, :3].astype(np.float64)
        p0, p1, p2 = (L[k][j, :3].astype(np.float64) for k in ("p0", "p1", "p2"))
        M = np.stack([p1 - p0, p2 - p0], axis=1)
        b, *_ = np.linalg.lstsq(M, (P - p0).T, rcond=None)
        b1, b2 = b
        assert np.all(b1 >= -1e-5) and np.all(b2 >= -1e-5) and np.all(b1 + b2 <= 1 + 1e-5)
        # cells: 10 strips in b1 + b2 (area ∝ (k+1)^2 - k^2) x 2 halves b1 < b2
        s = np.clip(((b1 + b2) * 10).astype(int), 0, 9)
        h = (b1 < b2).astype(int)
        cnt = np.bincount(s * 2 + h, minlength=20)
        strip = ((np.arange(10) + 1) ** 2 - np.arange(10) ** 2) / 100.0
        exp = np.repeat(strip / 2, 2) * sel.sum()
        assert stats.chisquare(cnt, exp).pvalue > 1e-3, (j, cnt, exp)


def test_camera_direction_project_roundtrip_and_importance(ctx, cbox_path):
    sc = pp.load_scene(cbox_path)
    ds = DeviceScene(sc, ctx, resolution=(64, 48))
    rng = np.random.default_rng(3)
    n = 4096
    q = np.zeros((n, 4), np.float32)
    q[:, 0] = rng.uniform(0, 64, n)
    q[:, 1] = rng.uniform(0, 48, n)
    q[:, 2] = rng.uniform(10, 2000, n)
    mf = cl.mem_flags
    qb = cl.Buffer(ctx.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=q)
    ob = cl.Buffer(ctx.context, mf.WRITE_ONLY, n * 16)
    _run(ctx, ds, "probe_camera_roundtrip", n, qb, np.int32(n), ob)
    out = np.empty((n, 4), np.float32)
    cl.enqueue_copy(ctx.queue, out, ob)
    assert np.all(out[:, 3] == 1)
    np.testing.assert_allclose(out[:, 0], q[:, 0], atol=2e-3)
    np.testing.assert_allclose(out[:, 1], q[:, 1], atol=2e-3)
    # We integrates to 1 over the image: ∫ We cos(theta) dω = ∫_image dA / A = 1 (pbrt's normalisation)
    cam = ds.camera[0]
    t, a = float(cam["tan_half_fov"]), float(cam["aspect"])
    sx = (2 * q[:, 0] / 64 - 1) * t * a
    sy = (1 - 2 * q[:, 1] / 48) * t
    cos = 1 / np.sqrt(1 + sx ** 2 + sy ** 2)
    np.testing.assert_allclose(out[:, 2], 1 / (float(cam["image_plane_area"]) * cos ** 4), rtol=1e-4)
    assert math.isclose(float(cam["image_plane_area"]), (2 * t) ** 2 * a, rel_tol=1e-6)
