"""Path tracer against closed-form answers: furnaces and an analytic direct-light scene.

Tolerances come from the renderer's own variance estimate (the film's second moment): the pixels
of a path-traced image are independent, so the standard error of a pixel average is
sqrt(sum var) / n. The thresholds are Gaussian quantiles (|z| < 4.5 means a false alarm rate of
about 7e-6 per check), not fitted to pass.
"""
import math

import numpy as np
import pytest
from scipy import stats

import pyrender_pmc as pp

Z_MAX = 4.5


def inverted_cube(half=1.0):
    """A closed cube whose triangles face inward (winding normal toward the centre)."""
    import trimesh
    m = trimesh.creation.box(extents=(2 * half,) * 3)
    return m.vertices.tolist(), m.faces[:, ::-1].tolist()


def furnace_scene(albedo, emission, max_segments, res=48):
    v, f = inverted_cube()
    return {
        "camera": {"origin": [0.1, -0.05, 0.2], "target": [0.3, 0.2, 1.0], "up": [0, 1, 0], "fov": 70,
                   "resolution": [res, res]},
        "materials": {"wall": {"type": "diffuse", "reflectance": [albedo] * 3}},
        "shapes": [{"type": "triangles", "vertices": v, "indices": f, "material": "wall",
                    "emission": [emission] * 3}],
        "integrator": {"max_segments": max_segments, "rr_start": 5},
    }


def test_inverted_cube_faces_inward():
    v, f = inverted_cube()
    v = np.asarray(v)
    tri = v[np.asarray(f)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.einsum("ij,ij->i", n, -tri.mean(axis=1)) > 0)


@pytest.mark.parametrize("albedo,max_segments,spp", [(0.5, 32, 32), (0.95, 3, 32), (0.95, 32, 128)])
def test_furnace(albedo, max_segments, spp):
    """Emission L and albedo a everywhere: L (1 - a^D) / (1 - a) with at most D segments."""
    L = 0.7
    expected = L * (1 - albedo ** max_segments) / (1 - albedo)
    r = pp.render(furnace_scene(albedo, L, max_segments), spp=spp, seed=3)
    img, var = r.image.astype(np.float64), r.variance.astype(np.float64)
    n = img[..., 0].size
    for c in range(3):
        mean = img[..., c].mean()
        se = math.sqrt(var[..., c].sum()) / n
        z = (mean - expected) / se
        assert abs(z) < Z_MAX, f"channel {c}: mean {mean:.5f} expected {expected:.5f} (z = {z:.2f}, se {se:.2e})"
    # the test has power: a 1 % bias would be many standard errors
    assert se < 0.002 * expected
    assert r.stats["nonfinite_samples"] == 0


# ---- analytic direct light ------------------------------------------------------------------------

# wound so that (v1 - v0) x (v2 - v0) = -y: it faces the floor
LIGHT = np.array([[0.5, 2.0, -0.5], [0.5, 2.0, 0.5], [-0.5, 2.0, 0.5], [-0.5, 2.0, -0.5]])
LIGHT_L = np.array([3.0, 2.0, 1.0])
RHO = 0.6


def direct_scene(res, light_faces_down=True):
    quad = LIGHT.tolist() if light_faces_down else LIGHT[::-1].tolist()
    return {
        "camera": {"origin": [0.0, 3.0, -4.0], "target": [0.0, 0.0, 0.0], "up": [0, 1, 0], "fov": 30,
                   "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [RHO] * 3}, "black": {"type": "null"}},
        "shapes": [
            {"type": "quad", "material": "floor",
             "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
            {"type": "quad", "material": "black", "emission": LIGHT_L.tolist(), "vertices": quad},
        ],
        "integrator": {"max_segments": 2},
    }


def polygon_irradiance(p, n, poly):
    """Lambert's formula: irradiance at points p (N,3) with normal n from a unit-radiance polygon."""
    v = poly[None, :, :] - p[:, None, :]
    v /= np.linalg.norm(v, axis=2, keepdims=True)
    w = np.roll(v, -1, axis=1)
    theta = np.arccos(np.clip(np.einsum("nkc,nkc->nk", v, w), -1, 1))
    c = np.cross(v, w)
    c /= np.linalg.norm(c, axis=2, keepdims=True)
    return 0.5 * np.abs(np.sum(theta * (c @ n), axis=1))


def expected_direct_image(scene_dict, res, sub=8):
    """Pixel averages of rho/pi * E over each pixel's footprint on the floor (sub x sub quadrature)."""
    sc = pp.load_scene(scene_dict)
    from pyrender_pmc.scene.device import camera_record
    cam = camera_record(sc)[0]
    o = cam["origin"][:3].astype(np.float64)
    f, r, u = (cam[k][:3].astype(np.float64) for k in ("forward", "right", "up"))
    t, a = float(cam["tan_half_fov"]), float(cam["aspect"])
    s = (np.arange(sub) + 0.5) / sub
    ys, xs, sy, sx = np.meshgrid(np.arange(res), np.arange(res), s, s, indexing="ij")
    X, Y = (xs + sx).reshape(-1), (ys + sy).reshape(-1)
    d = f[None] + ((2 * X / res - 1) * t * a)[:, None] * r[None] + ((1 - 2 * Y / res) * t)[:, None] * u[None]
    tt = -o[1] / d[:, 1]
    p = o[None] + tt[:, None] * d
    E = polygon_irradiance(p, np.array([0.0, 1.0, 0.0]), LIGHT)
    val = (RHO / math.pi) * E
    return val.reshape(res, res, sub * sub).mean(axis=2)[..., None] * LIGHT_L[None, None, :]


def test_direct_light_matches_lambert_polygon_formula():
    res = 48
    sd = direct_scene(res)
    r = pp.render(sd, spp=64, seed=11)
    ref = expected_direct_image(sd, res)
    img, var = r.image.astype(np.float64), r.variance.astype(np.float64)
    # the light itself is not in view and every pixel sees the floor
    z = (img - ref) / np.sqrt(var + 1e-30)
    chi2 = float(np.sum(z ** 2))
    dof = z.size
    p = stats.chi2.sf(chi2, dof)
    assert p > 1e-4, f"chi2 {chi2:.1f} for {dof} dof (p = {p:.2e})"
    # whole-image mean, per channel
    for c in range(3):
        se = math.sqrt(var[..., c].sum()) / img[..., c].size
        zc = (img[..., c].mean() - ref[..., c].mean()) / se
        assert abs(zc) < Z_MAX, f"channel {c}: z = {zc:.2f}"


def test_direct_light_winding():
    n = np.cross(LIGHT[1] - LIGHT[0], LIGHT[2] - LIGHT[0])
    assert n[1] < 0 and abs(n[0]) == 0 and abs(n[2]) == 0


def test_light_is_one_sided():
    """The same quad wound the other way emits upward, away from the floor: the image is black."""
    r = pp.render(direct_scene(16, light_faces_down=False), spp=4, seed=1)
    assert float(r.image.max()) == 0.0
