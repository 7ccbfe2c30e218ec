"""Refraction guarded twice (issue 22, item 2): the perturbations' targets through refracting vertices.

(a) On the parallel glass slab of tests/test_pmc_lens_new.py (E D S S L: floor x1 new, slab bottom x2 held, slab top
    x3 and light point x4 new), the kernel's acceptance ratio f(y) / f(x) of lens="new" proposals equals
    C(y) J(y) / (C(x) J(x)), with C the slab's analytic target and J = dA(x4) / dA(x2) at fixed x1 by finite
    differences of the slab map: the check the tilted mirror does for a reflection, here through two refractions.
    A planted defect, the cosine of the transmitted side instead of the incident side at the held refracting
    vertex (-D PMC_TEST_LINK_TRANSMITTED_COSINE, kernels/pmc/perturb_lens_new.h), fails it.
(b) Through a curved refractor, an analytic glass sphere between a floor and a small light (its caustic E D S S L):
    chains started from exact samples of C keep C's pixel distribution after 100 mutations (chi^2, as the slab and
    mirror checks), for lens="new" (sphere entry x2 held, exit and light point new) and for Veach's caustics
    perturbation (light point held, the rest re-traced from it). The exact samples come from light tracing in numpy
    with rejection (sphere_exact_samples), the light tracer's density: the caustics perturbation's formula, resting
    on the conservation of etendue through the sphere (checked by finite differences); lens="new"'s target in
    (u, A(x2)) is a different derivation, so its run checks the two against each other, and the caustics run checks
    that kernel's re-trace, angle ranges and acceptance.
    Planted: the transmitted-side cosine (lens="new") and the caustics perturbation's dropped du/dA(x1)
    (-D PMC_TEST_DROP_CAUSTIC_JACOBIAN) each fail it.
"""
import functools

import numpy as np
import pyopencl as cl
import pytest

import pyrender_pmc as pp
from pyrender_pmc import layout
from pyrender_pmc.integrators.pmc import PMCSettings
from pyrender_pmc.scene.device import DeviceScene, camera_record

from pmc_probes import (LE, MAXV, VTX_DIFFUSE, VTX_EMITTER, VTX_INSIDE, VTX_REFRACT, VTX_SPECULAR,
                        assert_chains_keep_the_target, camera_project, final_chi2, run_chains, run_proposals,
                        set_camera_vertex, set_vertex)
from test_pmc_lens_new import (SLAB_IOR, SLAB_LY, SLAB_T, _fresnel, _refract, _sphere_t, slab_exact_samples,
                               slab_paths, slab_scene, slab_target)

COSINE_DEFECT = "PMC_TEST_LINK_TRANSMITTED_COSINE"


# ---- (a) the slab: the kernel's ratio against C J with J by finite differences -------------------------------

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
    exact samples; measured: 1.5e-5 at most), the ratios varying (the check has teeth)"""
    kern, ref, theta = slab_ratios_vs_fd(ctx)
    assert np.all(ref > 0)
    np.testing.assert_allclose(kern, ref, rtol=2e-3)
    assert np.std(np.log(ref)) > 0.01
    assert np.ptp(theta) > 0.3  # the incidence angle at the held vertex varies over the proposals


@pytest.mark.statistical
def test_slab_ratio_check_detects_the_transmitted_cosine(ctx):
    """the same check with the link's cosine taken on the transmitted side of the held slab bottom
    (-D PMC_TEST_LINK_TRANSMITTED_COSINE) fails: some ratio is off by more than 1 % (5x the tolerance; measured:
    38 % at most, 2.5 % in the median: the incidence angle at the held vertex spans 0 .. 62 degrees)"""
    kern, ref, _ = slab_ratios_vs_fd(ctx, defines={COSINE_DEFECT: 1})
    assert np.max(np.abs(kern / ref - 1)) > 1e-2


# ---- (b) a curved refractor: chains through an analytic glass sphere keep the target ------------------------
# A floor, a glass sphere above it and a small light above the sphere (facing down). Paths E D S S L: floor x1 ->
# sphere x2 (where the eye-side path enters; held by lens="new") -> sphere x3 (exit toward the light) -> light
# point x4. The floor lies well beyond the sphere's focus and the light is extended, so the caustic is a broad
# spot (with its fold ring blurred); the camera frames it and sees neither the sphere nor the light.

SPH_C, SPH_R, SPH_IOR = np.array([0.0, 1.6, 0.0]), 0.4, 1.5
SPH_LY, SPH_LH = 3.0, 0.3  # the light's height and half width
SPH_LIGHT = np.array([[SPH_LH, SPH_LY, -SPH_LH], [SPH_LH, SPH_LY, SPH_LH], [-SPH_LH, SPH_LY, SPH_LH],
                      [-SPH_LH, SPH_LY, -SPH_LH]])  # faces -y
SPH_RES = 32


def sphere_scene(res):
    return pp.load_scene({
        "camera": {"origin": [0.0, 1.2, -2.2], "target": [0.0, 0.0, 0.0], "fov": 40, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"},
                      "glass": {"type": "dielectric", "int_ior": SPH_IOR, "ext_ior": 1.0}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "k", "emission": [LE] * 3, "vertices": SPH_LIGHT.tolist()},
                   {"type": "sphere", "material": "glass", "center": SPH_C.tolist(), "radius": SPH_R}],
        "integrator": {"max_segments": 4},
    })


def sphere_chain(p, w):
    """the ray from p in unit direction w refracted into the glass sphere at its near root and out at its far root:
    (ok, entry point, exit point, direction out); ok: the sphere is hit (no total reflection on a sphere's chord)"""
    t_in, _ = _sphere_t(p, w, SPH_C, SPH_R)
    ok = t_in > 0
    a = p + np.nan_to_num(t_in)[:, None] * w
    wi, ok1 = _refract(-w, (a - SPH_C) / SPH_R, SPH_IOR)
    wi = np.nan_to_num(wi)
    _, t_out = _sphere_t(a, wi, SPH_C, SPH_R)
    b = a + np.nan_to_num(t_out)[:, None] * wi
    wo, ok2 = _refract(-wi, -(b - SPH_C) / SPH_R, 1 / SPH_IOR)
    return ok & ok1 & ok2 & np.isfinite(t_out), a, b, np.nan_to_num(wo)


def to_plane(p, w, height):
    """where the ray p + t w meets the horizontal plane y = height (t > 0 assumed by the callers' checks)"""
    return p + ((height - p[:, 1]) / np.where(w[:, 1] != 0, w[:, 1], 1.0))[:, None] * w


def cone_direction(axis, cos_t, phi):
    """unit directions at angle arccos(cos_t) from the unit axes (azimuth phi)"""
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axis, e1)
    sin_t = np.sqrt(1 - cos_t ** 2)
    return cos_t[:, None] * axis + sin_t[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def sphere_light_paths(cam, y, w0):
    """Light paths y -> x3 -> x2 -> x1 traced in numpy: from the light point y in unit direction w0, refracted into
    the sphere at x3 and out at x2, to the floor point x1. Returns (ok, u, x1, x2, x3, w) with w the target's density
    per unit light area and solid angle at y up to a constant: C |du / d omega_y| = rho/pi (1 - F(x3)) (1 - F(x2)) Le
    |cos_y| du/dA(x1), the light tracer's contribution (the chain's generalised geometry d omega_1 / dA(y) is
    |cos_y| d omega_y / (|cos_1| dA(x1)), the conservation of etendue with ior 1 at both ends, which
    test_sphere_chain_geometry_conserves_etendue checks by finite differences; d omega_y / dA(x1) cancels against the
    change of variables, and |cos_1| against the floor's shading cosine). ok: the sphere is hit, x1 is in the image
    and the camera sees it."""
    ok, x3, x2, w2 = sphere_chain(y, w0)
    ok &= w2[:, 1] < 0
    x1 = to_plane(x2, w2, 0.0)
    u, we = camera_project(cam, x1)
    o = cam["origin"][:3].astype(np.float64)
    ok &= np.all((u >= 0) & (u < np.array([cam["width"], cam["height"]])), 1)
    tc, _ = _sphere_t(o, we, SPH_C, SPH_R)
    ok &= ~(tc < np.linalg.norm(x1 - o, axis=1))  # the sphere does not hide x1 (the light is above the camera)
    fw = cam["forward"][:3].astype(np.float64)
    du_dA = np.abs(we[:, 1]) / ((we @ fw) ** 3 * np.sum((x1 - o) ** 2, 1))  # the pinhole's, up to W H / A
    n3, n2 = (x3 - SPH_C) / SPH_R, (x2 - SPH_C) / SPH_R
    T = (1 - _fresnel(np.abs((w0 * n3).sum(1)), SPH_IOR)) * (1 - _fresnel(np.abs((w2 * n2).sum(1)), SPH_IOR))
    return ok, u, x1, x2, x3, np.where(ok, T * np.abs(w0[:, 1]) * du_dA, 0.0)


def sphere_exact_samples(cam, n, rng, pilot=200_000, batch=200_000):
    """Exact samples of the target C over the sphere's caustic paths, by rejection from light tracing: y uniform on
    the light, the direction uniform in the cone of the sphere seen from y (solid angle Omega(y)), accepted with
    probability Omega(y) w / envelope (w of sphere_light_paths: the target's density per light area and solid
    angle); the envelope is 1.25 x the largest value of a pilot sample, and every draw is checked against it.
    Returns u, y, x1, x2, x3."""
    assert cam["origin"][1] < SPH_LY  # camera rays to the floor go down: the light never hides x1

    def draw(k):
        y = SPH_LIGHT[0] + rng.uniform(0, 1, (k, 1)) * (SPH_LIGHT[1] - SPH_LIGHT[0]) + \
            rng.uniform(0, 1, (k, 1)) * (SPH_LIGHT[3] - SPH_LIGHT[0])
        cos_a = np.sqrt(1 - SPH_R ** 2 / np.sum((SPH_C - y) ** 2, 1))
        axis = (SPH_C - y) / np.linalg.norm(SPH_C - y, axis=1, keepdims=True)
        w0 = cone_direction(axis, 1 - rng.uniform(0, 1, k) * (1 - cos_a), rng.uniform(0, 2 * np.pi, k))
        ok, u, x1, x2, x3, w = sphere_light_paths(cam, y, w0)
        return w * 2 * np.pi * (1 - cos_a), (u, y, x1, x2, x3)
    env = 1.25 * draw(pilot)[0].max()
    out, got = [[] for _ in range(5)], 0
    while got < n:
        w, arrays = draw(batch)
        assert w.max() < env, "the envelope is too low"
        acc = rng.uniform(0, env, batch) < w
        for lst, arr in zip(out, arrays):
            lst.append(arr[acc])
        got += int(acc.sum())
    return [np.concatenate(a)[:n] for a in out]


def sphere_paths(sc, cam, u, y, x1, x2, x3):
    """stored paths camera -> floor x1 -> sphere x2 -> sphere x3 -> light point y (P, 5) of sphere_scene (the light
    is prim 2, the sphere prim 4: after the 4 triangles), raster points u"""
    v = np.zeros((len(u), 5), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, u)
    glass = sc.material_index("glass")
    set_vertex(v, 1, x1, (0, 1, 0), VTX_DIFFUSE, sc.material_index("floor"))
    set_vertex(v, 2, x2, (x2 - SPH_C) / SPH_R, VTX_SPECULAR | VTX_REFRACT, glass, prim=4)
    set_vertex(v, 3, x3, (x3 - SPH_C) / SPH_R, VTX_SPECULAR | VTX_REFRACT | VTX_INSIDE, glass, prim=4)
    set_vertex(v, 4, y, (0, -1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("k"), prim=2, light=0)
    return v


@functools.lru_cache(maxsize=1)
def _sphere_samples(P):
    """exact samples for the chains and, independent of them, 4 P for the expected histogram (once for all runs)"""
    cam = camera_record(sphere_scene(SPH_RES))[0]
    rng = np.random.default_rng(89)
    return sphere_exact_samples(cam, P, rng), sphere_exact_samples(cam, 4 * P, rng)[0]


def run_sphere_chains(ctx, perturbation, defines=None, P=20_000, launches=4):
    """final raster points of P chains started at exact samples, after launches x 25 mutations of `perturbation`
    ("lens-new" or "caustic") each: (u, final, u2, stats)"""
    sc = sphere_scene(SPH_RES)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    (u, y, x1, x2, x3), u2 = _sphere_samples(P)
    v = sphere_paths(sc, cam, u, y, x1, x2, x3)
    opts = dict(lens="new") if perturbation == "lens-new" else dict(perturbations=("caustic",))
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0), adapt_alpha="off",
                                                    **opts), seed=97, defines=defines, launches=launches)
    return u, final, u2, p.stats


SPHERE_DEFECT = {"lens-new": COSINE_DEFECT, "caustic": "PMC_TEST_DROP_CAUSTIC_JACOBIAN"}


@pytest.mark.parametrize("perturbation", ["lens-new", "caustic"])
@pytest.mark.statistical
def test_sphere_chains_keep_the_target_distribution(ctx, perturbation):
    """chains through the glass sphere, started at exact samples of C, keep C's pixel distribution after 100
    mutations (chi^2 against an independent exact sample), every mutation of the one perturbation tried (measured,
    20 000 chains: chi^2 53 and 54 over 52 cells, p 0.38 and 0.36; acceptance 0.70 and 0.94)"""
    u, final, u2, st = run_sphere_chains(ctx, perturbation)
    key = "lens_new" if perturbation == "lens-new" else "caustic"
    assert_chains_keep_the_target(u, final, u2, st, key, SPH_RES, perturbation)


@pytest.mark.parametrize("perturbation", ["lens-new", "caustic"])
@pytest.mark.statistical
def test_sphere_check_detects_a_planted_defect(ctx, perturbation):
    """the same check fails with lens="new"'s link cosine on the transmitted side of the held sphere vertex
    (PMC_TEST_LINK_TRANSMITTED_COSINE), and with the caustics perturbation's du/dA(x1) dropped
    (PMC_TEST_DROP_CAUSTIC_JACOBIAN) (measured, 20 000 chains: chi^2 500 and 804 over 52 cells, p 6e-75 and 5e-136;
    the incidence angle at the held sphere vertex spans 0 .. 82 degrees)"""
    u, final, u2, _ = run_sphere_chains(ctx, perturbation, defines={SPHERE_DEFECT[perturbation]: 1})
    chi2, p, cells = final_chi2(u, final, u2, SPH_RES)
    assert p < 1e-6, f"{perturbation}: {SPHERE_DEFECT[perturbation]} not detected: chi2 {chi2:.1f} over {cells} cells"


def test_sphere_chain_geometry_conserves_etendue():
    """the sampler's claim (sphere_light_paths): through the sphere, the generalised geometry d omega_1 / dA(y) at
    fixed x1 equals |cos_y| / |cos_1| d omega_y / dA(x1) at fixed y, both by finite differences of the numpy chain
    (from the light to the floor, and from the floor to the light plane); and Snell's law at both sphere vertices"""
    cam = camera_record(sphere_scene(SPH_RES))[0]
    rng = np.random.default_rng(5)
    u, y, x1, x2, x3 = sphere_exact_samples(cam, 2000, rng, pilot=20_000, batch=20_000)
    unit = lambda w: w / np.linalg.norm(w, axis=-1, keepdims=True)
    w0, w1 = unit(x3 - y), unit(x2 - x1)
    for p, a, b in ((x3, unit(y - x3), unit(x2 - x3)), (x2, unit(x1 - x2), unit(x3 - x2))):
        n = (p - SPH_C) / SPH_R
        sin_out, sin_in = np.linalg.norm(np.cross(a, n), axis=1), np.linalg.norm(np.cross(b, n), axis=1)
        np.testing.assert_allclose(sin_out, SPH_IOR * sin_in, rtol=1e-7, atol=1e-9)

    def area_per_solid_angle(p, w, land):  # |dA / d omega| of the map direction w at p -> landing point (x, z)
        e1 = unit(np.cross(w, [1.0, 0.0, 0.0]))
        e2 = np.cross(w, e1)
        h = 1e-6
        d = [(land(p, unit(w + h * e)) - land(p, unit(w - h * e)))[:, [0, 2]] / (2 * h) for e in (e1, e2)]
        return np.abs(d[0][:, 0] * d[1][:, 1] - d[0][:, 1] * d[1][:, 0])

    def to_floor(p, w):
        ok, _, b, wo = sphere_chain(p, w)
        assert ok.all()
        return to_plane(b, wo, 0.0)

    def to_light(p, w):
        ok, _, b, wo = sphere_chain(p, w)
        assert ok.all()
        return to_plane(b, wo, SPH_LY)
    np.testing.assert_allclose(to_floor(y, w0), x1, atol=1e-9)
    np.testing.assert_allclose(to_light(x1, w1), y, atol=1e-9)  # the chain is reversible
    g = 1 / area_per_solid_angle(x1, w1, to_light)
    dw_y_dA1 = 1 / area_per_solid_angle(y, w0, to_floor)
    np.testing.assert_allclose(g, np.abs(w0[:, 1]) / np.abs(w1[:, 1]) * dw_y_dA1, rtol=1e-5)
    assert np.ptp(np.log(g)) > 0.5  # the chain's geometry varies over the samples
    assert np.ptp(np.log(np.abs(w0[:, 1]) / np.abs(w1[:, 1]))) > 0.3  # and so does the cosine ratio (0.9 .. 1.9)
