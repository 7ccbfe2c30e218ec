"""Refraction guarded twice (issue 22, item 2): the perturbations' targets through refracting vertices.

(a) On the parallel glass slab of tests/test_pmc_lens_new.py (E D S S L: floor x1 new, slab bottom x2 held, slab top
    x3 and light point x4 new), the kernel's acceptance ratio f(y) / f(x) of lens="new" proposals equals
    C(y) J(y) / (C(x) J(x)), with C the slab's analytic target and J = dA(x4) / dA(x2) at fixed x1 by finite
    differences of the slab map: the check the tilted mirror does for a reflection, here through two refractions.
    A planted defect, the cosine of the transmitted side instead of the incident side at the held refracting
    vertex (-D PMC_TEST_LINK_TRANSMITTED_COSINE, kernels/pmc/perturb_lens_new.h), fails it.
"""
import numpy as np
import pyopencl as cl
import pytest

from pyrender_pmc import layout
from pyrender_pmc.scene.device import DeviceScene, camera_record

from pmc_probes import (MAXV, VTX_DIFFUSE, VTX_EMITTER, VTX_INSIDE, VTX_REFRACT, VTX_SPECULAR, run_proposals,
                        set_camera_vertex, set_vertex)
from test_pmc_lens_new import SLAB_B, SLAB_IOR, SLAB_LY, SLAB_T, slab_exact_samples, slab_scene, slab_target

COSINE_DEFECT = "PMC_TEST_LINK_TRANSMITTED_COSINE"


# ---- (a) the slab: the kernel's ratio against C J with J by finite differences -------------------------------

def slab_paths(sc, cam, u, y, x1, x2, x3):
    """stored paths camera -> floor x1 -> slab bottom x2 -> slab top x3 -> light point y (P, 5) of slab_scene
    (the bottom is prim 2, the top prim 4, the light prim 6), raster points u"""
    v = np.zeros((len(u), 5), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, u)
    glass = sc.material_index("glass")
    set_vertex(v, 1, x1, (0, 1, 0), VTX_DIFFUSE, sc.material_index("floor"))
    set_vertex(v, 2, x2, (0, -1, 0), VTX_SPECULAR | VTX_REFRACT, glass, prim=2)
    set_vertex(v, 3, x3, (0, 1, 0), VTX_SPECULAR | VTX_REFRACT | VTX_INSIDE, glass, prim=4)
    set_vertex(v, 4, y, (0, -1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("k"), prim=6, light=0)
    return v


def slab_light_point(x1, x2):
    """the light point of the ray x1 -> x2 refracted into the slab's bottom, out of its top, up to the light plane"""
    w = x2 - x1
    w /= np.linalg.norm(w, axis=-1, keepdims=True)
    wt = w.copy()
    wt[..., [0, 2]] /= SLAB_IOR  # Snell: the horizontal component shrinks by 1/ior
    wt[..., 1] = np.sqrt(1 - (wt[..., 0] ** 2 + wt[..., 2] ** 2))
    x3 = x2 + ((SLAB_T - x2[..., 1]) / wt[..., 1])[..., None] * wt
    return x3 + ((SLAB_LY - SLAB_T) / w[..., 1])[..., None] * w  # out of the top: the direction of x1 -> x2 again


def slab_jacobian(x1, x2):
    """dA(light point) / dA(slab bottom point x2) at fixed x1, by central finite differences of slab_light_point
    (both planes horizontal: the determinant of the (x, z) map)"""
    h = 1e-5
    ex, ez = np.array([h, 0.0, 0.0]), np.array([0.0, 0.0, h])
    dx = (slab_light_point(x1, x2 + ex) - slab_light_point(x1, x2 - ex)) / (2 * h)
    dz = (slab_light_point(x1, x2 + ez) - slab_light_point(x1, x2 - ez)) / (2 * h)
    return np.abs(dx[..., 0] * dz[..., 2] - dx[..., 2] * dz[..., 0])


def slab_ratios_vs_fd(ctx, defines=None, n=4096, starts=8):
    """the kernel's f_y / f_x for lens="new" proposals from `starts` exact samples of the slab's C (paths E D S S L),
    and the ratio C(u, y) J(y) / (C(x) J(x)) (the target in coordinates (u, A(x2)), J = slab_jacobian); also the
    incidence angles (radians) at the held x2 of the proposals"""
    res = 32
    sc = slab_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(67)
    u, y, x1, x2, x3 = slab_exact_samples(cam, starts, rng, res, pilot=200_000)
    scratch = cl.Buffer(ctx.context, cl.mem_flags.READ_WRITE, n * MAXV * layout.PATH_VERTEX.itemsize)
    kern, ref, theta = [], [], []
    for k in range(starts):
        v = slab_paths(sc, cam, *(a[k:k + 1] for a in (u, y, x1, x2, x3)))
        out = run_proposals(ctx, ds, "probe_lens_new_proposals", v[0], u[k, 0], u[k, 1], [1.0, 3.0], [0.5, 0.5], n,
                            chunk=n, seed=11 + k, rows=2, defines=defines, scratch=scratch)
        ys = np.empty((n, MAXV), layout.PATH_VERTEX)
        cl.enqueue_copy(ctx.queue, ys, scratch)
        ok = (out[:, 0, 3] == 1) & (out[:, 1, 2] > 0)
        assert ok.sum() > 100, ok.sum()
        assert np.abs(ys[ok, 2]["p"][:, :3] - x2[k]).max() < 1e-5  # the slab bottom point is held
        uy = u[k] + out[ok, 0, :2].astype(np.float64)
        ly = ys[ok, 4]["p"][:, :3].astype(np.float64)
        x1y = ys[ok, 1]["p"][:, :3].astype(np.float64)
        cy, x1a, x2a, _ = slab_target(cam, uy, ly)
        assert np.abs(x2a - x2[k]).max() < 1e-3  # the analytic bottom point of the new path is the held one
        assert np.abs(x1a - x1y).max() < 1e-3
        jy, jx = slab_jacobian(x1y, x2a), slab_jacobian(x1[k:k + 1], x2[k:k + 1])
        kern.append(out[ok, 1, 2].astype(np.float64))
        ref.append(cy * jy / (slab_target(cam, u[k:k + 1], y[k:k + 1])[0] * jx))
        w = x2[k] - x1y
        theta.append(np.arccos(w[:, 1] / np.linalg.norm(w, axis=1)))
    return np.concatenate(kern), np.concatenate(ref), np.concatenate(theta)


@pytest.mark.statistical
def test_slab_lens_new_ratio_matches_target_with_fd_jacobian(ctx):
    """lens="new" on the slab: f(y)/f(x) = C(y) J(y) / (C(x) J(x)) to 2e-3 for every proposal (4096 from each of 8
    exact samples), the ratios varying (the check has teeth)"""
    kern, ref, theta = slab_ratios_vs_fd(ctx)
    assert np.all(ref > 0)
    np.testing.assert_allclose(kern, ref, rtol=2e-3)
    assert np.std(np.log(ref)) > 0.01
    assert np.ptp(theta) > 0.3  # the incidence angle at the held vertex varies over the proposals


@pytest.mark.statistical
def test_slab_ratio_check_detects_the_transmitted_cosine(ctx):
    """the same check with the link's cosine taken on the transmitted side of the held slab bottom
    (-D PMC_TEST_LINK_TRANSMITTED_COSINE) fails: some ratio is off by more than 1 % (5x the tolerance)"""
    kern, ref, _ = slab_ratios_vs_fd(ctx, defines={COSINE_DEFECT: 1})
    assert np.max(np.abs(kern / ref - 1)) > 1e-2
