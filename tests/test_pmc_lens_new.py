"""The paper's new lens perturbation (kernels/pmc/perturb_lens_new.h, docs/lens-new.md).

(a) >= 10^6 proposals from one fixed caustic path E D S S L through the Cornell box's glass sphere: the
    raster point of the new first vertex (re-projected by the camera) is distributed with the mixture
    density sum_c alpha_c [r <= d_c] / (pi d_c^2) (chi^2 over r^2 x angle cells);
(b) the reverse move (back to the old raster point) returns the original path, every vertex, to 1e-4 of
    the scene scale, for every path form the box's seeds hold (E L, E D L, E D D L, E S S D L, E D S S L, ...);
(c) chains started from exact samples of C in analytic scenes (floor + small light: E D L; floor + tilted
    planar mirror + small light: the caustic E D S L, whose mirror point is held and whose light point is
    new) keep C's distribution (chi^2 on the final pixel histogram); the same check with the link edge's
    1/d^2 dropped (-D PMC_TEST_DROP_LINK_DISTANCE) fails on the floor scene; (c'') the same under a parallel glass
    slab (E D S S L: floor, slab bottom held, slab top and light point new; C analytic), with the same defect failing;
(b') E S+ L paths (the light reflected by / seen through the Cornell sphere), built analytically: moves possible and
    reversible, and chains (pt_classes=()) moved by the new perturbation, keeping their form;
(c') on the tilted mirror, the kernel's acceptance ratio equals C(y) J(y) / (C(x) J(x)) with C analytic and
    J = dA(light point)/dA(mirror point) by finite differences (the derivation's claim, checked
    independently), and with the Jacobian dropped (-D PMC_TEST_DROP_LENS_NEW_JACOBIAN: C's own chain factor
    reused, the pitfall) that check fails.
"""
import functools

import numpy as np
import pyopencl as cl
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc import layout
from pyrender_pmc.integrators.pmc import PMCSettings
from pyrender_pmc.scene.device import DeviceScene, camera_record

from pmc_probes import cbox_ds  # noqa: F401 (a fixture: pytest finds it in this module)
from pmc_probes import (LE, LIGHT, MAXV, assert_chains_keep_the_target, VTX_DIFFUSE, VTX_EMITTER, VTX_INSIDE, VTX_REFRACT, VTX_SPECULAR, ReverseProbe,
                        camera_rays, caustic_exact_samples, ds_maxv, exact_samples, final_chi2, find_paths, floor_start,
                        mirror_paths, mirror_scene, run_chains, run_proposals, seed_paths, set_camera_vertex,
                        set_vertex, signature)

RADII = np.array([2.0, 4.0, 8.0], np.float32)
ALPHA = np.array([0.5, 0.3, 0.2])


@pytest.fixture(scope="module")
def cbox_seeds(cbox_ds):
    return seed_paths(cbox_ds, n=16384)


# ---- (a) density --------------------------------------------------------------------------------------

@pytest.mark.statistical
def test_lens_new_first_vertex_density(ctx, cbox_ds, cbox_seeds):
    (path, px, py), = find_paths(*cbox_seeds, "DSSL", margin=9)
    n = 1_000_000
    out = run_proposals(ctx, cbox_ds, "probe_lens_new_proposals", path, px, py, RADII, ALPHA, n, chunk=1 << 16,
                        seed=31, rows=2)
    assert np.all(out[:, 1, 3] == len(path) - 1 + 1)  # h = n: the last chain is re-traced to a new light point
    dx, dy = out[:, 1, 0].astype(np.float64), out[:, 1, 1].astype(np.float64)
    assert np.all(np.isfinite(dx)), "every eye ray hits the closed box"
    # the re-projected first vertex is the sampled raster point (the eye ray really goes through u')
    assert np.max(np.hypot(dx - out[:, 0, 0], dy - out[:, 0, 1])) < 1e-2
    r2, phi = dx * dx + dy * dy, np.arctan2(dy, dx)
    d2 = RADII.astype(np.float64) ** 2
    r2_edges = np.unique(np.concatenate([np.linspace(a, b, 7) for a, b in zip(np.concatenate([[0], d2[:-1]]), d2)]))
    ph_edges = np.linspace(-np.pi, np.pi, 9)
    hist, _, _ = np.histogram2d(r2, phi, bins=[r2_edges, ph_edges])
    # analytic: density per unit area sum_c alpha_c [r <= d_c] / (pi d_c^2); a cell's area is d(r^2)/2 * d(phi)
    mid = 0.5 * (r2_edges[1:] + r2_edges[:-1])
    dens = np.array([sum(ALPHA[c] / (np.pi * d2[c]) for c in range(3) if m <= d2[c]) for m in mid])
    cell = dens[:, None] * (np.diff(r2_edges) / 2)[:, None] * np.diff(ph_edges)[None, :]
    assert abs(cell.sum() - 1) < 1e-9
    # the density the kernel reports agrees with the analytic one
    T = out[:, 0, 2].astype(np.float64)
    idx = np.clip(np.searchsorted(r2_edges, out[:, 0, 0].astype(np.float64) ** 2 + out[:, 0, 1] ** 2) - 1, 0, len(mid) - 1)
    inner = np.abs(np.sqrt(r2)[:, None] - RADII[None]).min(1) > 1e-3
    np.testing.assert_allclose(T[inner], dens[idx][inner], rtol=1e-4)
    exp = cell * n
    chi2 = float(((hist - exp) ** 2 / exp).sum())
    p = stats.chi2.sf(chi2, hist.size - 1)
    assert p > 1e-3, f"chi2 {chi2:.1f} over {hist.size} cells (p = {p:.2e})"
    ok = out[:, 0, 3] == 1
    assert ok.mean() > 0.2, ok.mean()  # a useful share of the proposals are complete caustic paths
    assert np.all(np.isfinite(out[ok, 1, 2])) and np.all(out[ok, 1, 2] >= 0)


# ---- (b) reversibility ----------------------------------------------------------------------------------

# form -> how many vertices a move displaces (held specular vertices and the unchanged tail stay)
FORMS = {"L": 1, "DL": 1, "DDL": 1, "SSDL": 3, "DSSL": 3, "DSSDL": 3, "SDL": 2, "DSDL": 2, "SSDDL": 3, "DDSSDL": 1}


@pytest.mark.parametrize("sig", FORMS)
def test_lens_new_reverse_move_returns_the_path(ctx, cbox_ds, cbox_seeds, sig):
    try:
        paths = find_paths(*cbox_seeds, sig, margin=3, count=5)
    except AssertionError:
        pytest.skip(f"no E{sig} seed path in this sample")
    scale = 559.2  # the box's size
    rng = np.random.default_rng(5)
    done = 0
    for path, px, py in paths:
        # the seeds' tracer offsets its rays along the normal, the re-trace along the ray: a seed is ~eps off
        # the family the retrace moves in. Project it first (a zero move; what any accepted move gives).
        first = ReverseProbe(ctx, cbox_ds, path, rows=2)
        o = first.move("probe_lens_new_reverse", px, py, 0, 0)
        if o[0, 0] != 1:
            continue
        probe = ReverseProbe(ctx, cbox_ds, first.moved_path()[:len(path)], rows=2)
        for _ in range(40):
            d = rng.uniform(-2.5, 2.5, 2).astype(np.float32)
            o = probe.move("probe_lens_new_reverse", px, py, d[0], d[1])
            assert o[0, 3] >= 1, "every path form is perturbable"
            if o[0, 0] in (0, 2):
                continue  # the forward move itself was impossible, or gave a path with C = 0
            assert o[0, 0] == 1, f"reverse of a possible move impossible (code {o[0, 0]}, {o[0, 2]})"
            assert o[0, 1] < 1e-4 * scale, f"reverse move ends {o[0, 1]:.2e} away from the original path"
            assert abs(o[0, 2]) < 2e-3
            done += 1
            # the expected vertices moved: all but the held ones and the unchanged tail
            assert o[1, 2] == FORMS[sig], (o[1], sig)
    assert done > 20, done


# ---- (c) stationarity ------------------------------------------------------------------------------------

def run_floor_chains(ctx, defines=None, P=100_000):
    res = 32
    ds, cam, rng, u, v = floor_start(ctx, P, seed=41, res=res)
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0), lens="new",
                                                    adapt_alpha="off"), seed=43, defines=defines)
    u2, _, _ = exact_samples(cam, 4 * P, rng, res)
    return u, final, u2, p.stats, res


# a tilted planar mirror: the chain's generalised geometry and the link edge's differ by a factor that varies
# over the image (for a mirror parallel to the light it is a constant, and a missing Jacobian would go unseen)
TILT_C = np.array([0.0, 3.0, 0.5])
TILT_N = np.array([0.45, -1.0, 0.0]) / np.linalg.norm([0.45, -1.0, 0.0])  # faces down (and tilted)
TILT_E1 = np.cross(TILT_N, [0.0, 0.0, 1.0]); TILT_E1 /= np.linalg.norm(TILT_E1)
TILT_E2 = np.cross(TILT_N, TILT_E1)
TILT_H = 2.0


def tilted_quad():
    q = [TILT_C + TILT_H * (a * TILT_E1 + b * TILT_E2) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), TILT_N) < 0:
        q = q[::-1]
    return np.array(q)


def tilted_scene(res):
    return mirror_scene(res, tilted_quad().tolist())


def tilted_target(cam, u, y):
    """C(u, y) for camera -> floor x1 -> tilted mirror m -> light point y: rho/pi |cos_1| 0.9 |cos_y| / L^2 Le,
    L the unfolded length x1 -> mirror image of y"""
    o, d = camera_rays(cam, u)
    t = -o[1] / d[:, 1]
    x1 = o[None] + t[:, None] * d
    ystar = y - 2 * ((y - TILT_C) @ TILT_N)[:, None] * TILT_N[None]
    w = ystar - x1
    L2 = np.sum(w * w, axis=1)
    w /= np.sqrt(L2)[:, None]
    s = ((TILT_C - x1) @ TILT_N) / (w @ TILT_N)
    m = x1 + s[:, None] * w
    on_mirror = (np.abs((m - TILT_C) @ TILT_E1) <= TILT_H) & (np.abs((m - TILT_C) @ TILT_E2) <= TILT_H) & (s > 0)
    w2 = y - m
    w2 /= np.linalg.norm(w2, axis=1, keepdims=True)
    s1 = (1.0 - x1[:, 1]) / w[:, 1]
    b = x1 + s1[:, None] * w
    blocked = (s1 < s) & (np.abs(b[:, 0]) <= 0.25) & (np.abs(b[:, 2]) <= 0.25)
    s2 = (1.0 - o[1]) / d[:, 1]
    bc = o[None] + s2[:, None] * d
    hidden = (s2 > 0) & (s2 < t) & (np.abs(bc[:, 0]) <= 0.25) & (np.abs(bc[:, 2]) <= 0.25)
    ok = (t > 0) & (w[:, 1] > 0) & (w2[:, 1] < 0) & (m[:, 1] > 1.0) & on_mirror & ~blocked & ~hidden
    c = 0.5 / np.pi * np.abs(w[:, 1]) * 0.9 * np.abs(w2[:, 1]) / L2 * LE
    return np.where(ok, c, 0.0), x1, m


def tilted_exact_samples(cam, n, rng, res):
    return caustic_exact_samples(cam, n, rng, res, target=tilted_target)


def run_mirror_chains(ctx, defines=None, P=100_000, tilted=True, launches=4):
    res = 32
    sc = tilted_scene(res) if tilted else mirror_scene(res)
    sampler = tilted_exact_samples if tilted else caustic_exact_samples
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(47)
    u, y, x1, m = sampler(cam, P, rng, res)
    v = mirror_paths(sc, cam, u, y, x1, m, TILT_N if tilted else (0, -1, 0))
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(4.0, 12.0), lens="new",
                                                    adapt_alpha="off"), seed=53, defines=defines, launches=launches)
    u2 = sampler(cam, 4 * P, rng, res)[0]
    return u, final, u2, p.stats, res


SCENES = {"floor": run_floor_chains, "tilted_mirror": run_mirror_chains}
DEFECT = {"floor": "PMC_TEST_DROP_LINK_DISTANCE", "tilted_mirror": "PMC_TEST_DROP_LENS_NEW_JACOBIAN"}


@pytest.mark.parametrize("scene", ["floor", "tilted_mirror", "slab"])
@pytest.mark.statistical
def test_lens_new_chains_keep_the_target_distribution(ctx, scene):
    u, final, u2, st, res = SCENES[scene](ctx)
    assert_chains_keep_the_target(u, final, u2, st, "lens_new", res, scene)   # every path moved by lens new


# the tilted mirror's missing Jacobian moves the final histogram by only a few % in 100 mutations (p ~ 0.1):
# it is caught by the direct ratio check below instead
@pytest.mark.parametrize("scene", ["floor", "slab"])
@pytest.mark.statistical
def test_lens_new_invariance_check_detects_a_wrong_link_geometry(ctx, scene):
    u, final, u2, st, res = SCENES[scene](ctx, defines={DEFECT[scene]: 1})
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p < 1e-6, f"{scene}: a wrong link geometry was not detected: chi2 {chi2:.1f} over {cells} cells"


# ---- (c') the acceptance ratio against an independent computation of the Jacobian ----------------------

def _tilted_jacobian(x1, m):
    """dA(light point) / dA(mirror point) at fixed x1, by central finite differences of the mirror map"""
    def light_point(mm):
        w = mm - x1
        w /= np.linalg.norm(w, axis=-1, keepdims=True)
        r = w - 2 * (w @ TILT_N)[..., None] * TILT_N
        t = (1.0 - mm[..., 1]) / r[..., 1]
        return mm + t[..., None] * r
    h = 1e-4
    da = (light_point(m + h * TILT_E1) - light_point(m - h * TILT_E1)) / (2 * h)
    db = (light_point(m + h * TILT_E2) - light_point(m - h * TILT_E2)) / (2 * h)
    return np.linalg.norm(np.cross(da, db), axis=-1)


def lens_new_ratios_vs_fd(ctx, defines=None, n=4096):
    """kernel's f_y / f_x for proposals from tilted-mirror caustic paths E D S L, and the ratio of
    C(u, y) dA(y)/dA(m) (the target in coordinates (u, mirror point), Jacobian by finite differences)"""
    res = 32
    sc = tilted_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(61)
    u, y, x1, m = tilted_exact_samples(cam, 8, rng, res)
    scratch = cl.Buffer(ctx.context, cl.mem_flags.READ_WRITE, n * MAXV * layout.PATH_VERTEX.itemsize)
    kern, ref = [], []
    for k in range(len(u)):
        v = mirror_paths(sc, cam, u[k:k + 1], y[k:k + 1], x1[k:k + 1], m[k:k + 1], TILT_N)
        out = run_proposals(ctx, ds, "probe_lens_new_proposals", v[0], u[k, 0], u[k, 1], [1.0, 3.0], [0.5, 0.5], n,
                            chunk=n, seed=5 + k, rows=2, defines=defines, scratch=scratch)
        ys = np.empty((n, MAXV), layout.PATH_VERTEX)
        cl.enqueue_copy(ctx.queue, ys, scratch)
        ok = (out[:, 0, 3] == 1) & (out[:, 1, 2] > 0)
        assert ok.sum() > 100
        assert np.abs(ys[ok, 2]["p"][:, :3] - m[k]).max() < 1e-5  # the mirror point is held
        uy = u[k] + out[ok, 0, :2].astype(np.float64)
        ly = ys[ok, 3]["p"][:, :3].astype(np.float64)
        x1y = ys[ok, 1]["p"][:, :3].astype(np.float64)
        cy, _, my = tilted_target(cam, uy, ly)
        cx, _, _ = tilted_target(cam, u[k:k + 1], y[k:k + 1])
        assert np.abs(my - m[k]).max() < 1e-3  # the analytic mirror point of the new path is the held one
        jy = _tilted_jacobian(x1y, my)
        jx = _tilted_jacobian(x1[k:k + 1], m[k:k + 1])
        kern.append(out[ok, 1, 2].astype(np.float64))
        ref.append(cy * jy / (cx * jx))
    return np.concatenate(kern), np.concatenate(ref)


@pytest.mark.statistical
def test_lens_new_ratio_matches_target_with_fd_jacobian(ctx):
    kern, ref = lens_new_ratios_vs_fd(ctx)
    assert np.all(ref > 0)
    np.testing.assert_allclose(kern, ref, rtol=2e-3)
    assert np.std(np.log(ref)) > 0.01  # the ratios vary: the check has teeth


@pytest.mark.statistical
def test_lens_new_ratio_check_detects_a_missing_jacobian(ctx):
    kern, ref = lens_new_ratios_vs_fd(ctx, defines={"PMC_TEST_DROP_LENS_NEW_JACOBIAN": 1})
    assert np.max(np.abs(kern / ref - 1)) > 1e-2


# ---- (d) the Cornell box and the dragon with lens="new" against the path-traced references: the control-
# variate agreement of tests/test_agreement_cv.py (configurations box/lens-new, dragon/lens-new, and
# box/variance+caustics/lens-new; a planted 2 % deposit error fails there)


# ---- (a') density over the re-bounced vertices, against the deterministic map in numpy --------------------

def _cbox_geometry(cbox_path):
    """the Cornell box as numpy data read from its scene file: triangles (T, 3, 3), their unit normals, whether
    each is the emitter, and the analytic glass sphere (centre, radius, ior)"""
    import json
    d = json.loads(open(cbox_path).read())
    tris, light = [], []
    for sh in d["shapes"]:
        if sh["type"] == "quad":
            q = np.array(sh["vertices"], np.float64)
            tris += [q[[0, 1, 2]], q[[0, 2, 3]]]
            light += [d["materials"][sh["material"]]["type"] == "null"] * 2
        else:
            sph = sh
    tris = np.array(tris)
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    glass = d["materials"][sph["material"]]
    assert glass["type"] == "dielectric" and glass.get("ext_ior", 1.0) == 1.0
    return tris, nrm, np.array(light), np.array(sph["center"], np.float64), float(sph["radius"]), float(glass["int_ior"])


def _nearest_triangle(o, d, tris, tmin=1e-6, tmax=None):
    """nearest triangle hit along o + t d, tmin < t < tmax (Moller-Trumbore): (t, index), t = inf on a miss"""
    N = len(d)
    best = np.full(N, np.inf if tmax is None else float(tmax))
    idx = np.full(N, -1)
    o = np.broadcast_to(o, d.shape)
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, (a, b, c) in enumerate(tris):
            e1, e2 = b - a, c - a
            px, py, pz = dy * e2[2] - dz * e2[1], dz * e2[0] - dx * e2[2], dx * e2[1] - dy * e2[0]
            inv = 1.0 / (px * e1[0] + py * e1[1] + pz * e1[2])
            sx, sy, sz = ox - a[0], oy - a[1], oz - a[2]
            uu = (sx * px + sy * py + sz * pz) * inv
            qx, qy, qz = sy * e1[2] - sz * e1[1], sz * e1[0] - sx * e1[2], sx * e1[1] - sy * e1[0]
            vv = (dx * qx + dy * qy + dz * qz) * inv
            t = (qx * e2[0] + qy * e2[1] + qz * e2[2]) * inv
            hit = (uu >= 0) & (vv >= 0) & (uu + vv <= 1) & (t > tmin) & (t < best)
            best[hit] = t[hit]
            idx[hit] = k
    if tmax is not None:
        best[idx < 0] = np.inf
    return best, idx


def _sphere_t(o, d, c, R):
    """the near and far roots of |o + t d - c| = R (d unit), NaN on a miss"""
    oc = o - c
    b = (oc * d).sum(-1)
    disc = b * b - ((oc * oc).sum(-1) - R * R)
    sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
    return -b - sq, -b + sq


def _refract(wo, n, eta):
    """bsdf_refract: wo toward the previous vertex, n on wo's side, eta = ior of the side entered / of wo's side"""
    ci = (wo * n).sum(-1)
    c2 = (ci * ci + eta * eta - 1) / (eta * eta)
    ct = np.sqrt(np.where(c2 > 0, c2, np.nan))
    w = -wo / eta + (ci / eta - ct)[:, None] * n
    return w / np.linalg.norm(w, axis=1, keepdims=True), c2 > 0


def cbox_caustic_map(geo, cam, u, x2):
    """The deterministic map u' -> (y1, x3, x4) of the move of a caustic E D S S L of the Cornell box whose sphere
    entry x2 is held: the camera ray through u' to its first hit y1 (a diffuse surface), the link y1 -> x2
    (unoccluded, arriving from outside), refraction into the sphere, the far root x3, refraction out (no TIR), and
    the ray to its first hit x4, which must be the light. Returns (ok, y1, x3, x4)."""
    tris, nrm, light, c, R, ior = geo
    o, d = camera_rays(cam, u)
    tq, iq = _nearest_triangle(o, d, tris)
    ts, _ = _sphere_t(o, d, c, R)
    ok = np.isfinite(tq) & ~(ts > 0) & ~light[np.maximum(iq, 0)]  # a diffuse first hit, before the sphere
    y1 = o + tq[:, None] * d
    w = x2[None] - y1
    L = np.linalg.norm(w, axis=1)
    w /= L[:, None]
    tb, _ = _nearest_triangle(y1, w, tris, tmin=1e-3, tmax=None)
    ok &= ~(tb < L - 1e-3)  # the link is not occluded
    n2 = (x2 - c) / R
    ok &= (-w @ n2) > 0  # arriving from outside
    d2, ok2 = _refract(-w, np.broadcast_to(n2, w.shape), ior)
    ok &= ok2
    _, t3 = _sphere_t(x2[None], d2, c, R)
    x3 = x2[None] + t3[:, None] * d2
    n3 = (x3 - c) / R
    d3, ok3 = _refract(-d2, -n3, 1.0 / ior)
    ok &= ok3 & np.isfinite(t3)
    t4, i4 = _nearest_triangle(x3, np.nan_to_num(d3), tris, tmin=1e-3)
    ok &= np.isfinite(t4) & light[np.maximum(i4, 0)]
    x4 = x3 + t4[:, None] * d3
    return ok, y1, x3, x4


def _mixture_disk(rng, n, radii, alpha):
    c = rng.choice(len(radii), n, p=alpha)
    r = radii[c] * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], -1)


@pytest.mark.statistical
def test_lens_new_rebounced_vertex_density(ctx, cbox_path, cbox_ds, cbox_seeds):
    """>= 10^6 proposals from one caustic E D S S L (floor, sphere entry held, sphere exit and light point new):
    the new light point's histogram (2-D, on the light) against the uniform disk density pushed through the
    deterministic map u' -> light point computed in numpy (chi^2); the kernel's vertices, at its own u', are the
    map's to float precision."""
    sc = pp.load_scene(cbox_path)
    cam = camera_record(sc, (128, 128))[0]
    geo = _cbox_geometry(cbox_path)
    (path, px, py), = find_paths(*cbox_seeds, "DSSL", margin=9)
    x2 = path[2]["p"][:3].astype(np.float64)
    n = 1_000_000
    out = run_proposals(ctx, cbox_ds, "probe_lens_new_vertices", path, px, py, RADII, ALPHA, n, chunk=1 << 16,
                        seed=77, rows=3, extra=(np.int32(3), np.int32(4)))
    ok_k = out[:, 0, 2] == 1
    uk = np.array([px, py]) + out[:, 0, :2].astype(np.float64)
    x3k, x4k = out[:, 1, :3].astype(np.float64), out[:, 2, :3].astype(np.float64)
    # pointwise (on 10^5 of them): the map at the kernel's own u' gives the kernel's vertices and successes
    sub = slice(0, 100_000)
    ok_m, _, x3m, x4m = cbox_caustic_map(geo, cam, uk[sub], x2)
    both = ok_k[sub] & ok_m
    assert (ok_k[sub] != ok_m).mean() < 1e-3, ((ok_k[sub] & ~ok_m).sum(), (ok_m & ~ok_k[sub]).sum())
    assert ok_k.mean() > 0.2, ok_k.mean()
    assert np.abs(x3k[sub][both] - x3m[both]).max() < 0.05  # mm, float32 over a 559 mm box
    assert np.abs(x4k[sub][both] - x4m[both]).max() < 0.2
    # the distribution: an independent numpy sample of u' from the mixture disk, pushed through the map
    rng = np.random.default_rng(83)
    n_np = 600_000
    ok_e, _, x3e, x4e = cbox_caustic_map(geo, cam, np.array([px, py]) + _mixture_disk(rng, n_np, RADII.astype(np.float64), ALPHA), x2)
    c, R = geo[3], geo[4]

    def sphere_angles(p):  # the exit point as (cos of its polar angle about +y, azimuth) on the sphere
        q = (p - c) / R
        return np.stack([q[:, 1], np.arctan2(q[:, 2], q[:, 0])], -1)
    for name, ke, ee in (("light point (x, z)", x4k[ok_k][:, [0, 2]], x4e[ok_e][:, [0, 2]]),
                         ("exit point (cos, phi)", sphere_angles(x3k[ok_k]), sphere_angles(x3e[ok_e]))):
        edges = [np.quantile(ee[:, 0], np.linspace(0, 1, 11)), np.quantile(ee[:, 1], np.linspace(0, 1, 11))]
        edges[0][[0, -1]] = -np.inf, np.inf
        edges[1][[0, -1]] = -np.inf, np.inf
        hk, _, _ = np.histogram2d(ke[:, 0], ke[:, 1], bins=edges)
        he, _, _ = np.histogram2d(ee[:, 0], ee[:, 1], bins=edges)
        e = he / n_np * n  # per proposal drawn: the valid share is checked too
        msk = e > 5
        assert msk.sum() > 50, name
        var = e + e * (n / n_np)
        chi2 = float(((hk[msk] - e[msk]) ** 2 / var[msk]).sum())  # independent Poisson cells: msk.sum() dof
        p = stats.chi2.sf(chi2, msk.sum())
        assert p > 1e-3, f"{name}: chi2 {chi2:.1f} over {msk.sum()} cells (p = {p:.2e})"
    # the check has teeth: the light points spread over many cells, not a point
    assert np.ptp(x4e[ok_e, 0]) > 5 and np.ptp(x4e[ok_e, 2]) > 5


# ---- (c'') stationarity in a refracted chain: a parallel glass slab over a floor -----------------------------
# camera below the slab, seeing the floor directly; paths E D S S L: floor x1 -> slab bottom x2 (held) -> slab top
# x3 (new) -> light point x4 (new): the caustic the slab casts. A parallel slab shifts a ray laterally and keeps its
# direction, so C is analytic.

SLAB_B, SLAB_T, SLAB_W, SLAB_IOR = 1.0, 1.3, 4.0, 1.5  # bottom, top, half width, ior
SLAB_LY = 2.0  # the light's height (LIGHT: 1 x 1 at y = 2, facing -y)


def slab_scene(res):
    top = [[-SLAB_W, SLAB_T, -SLAB_W], [-SLAB_W, SLAB_T, SLAB_W], [SLAB_W, SLAB_T, SLAB_W], [SLAB_W, SLAB_T, -SLAB_W]]
    bottom = [[x, SLAB_B, z] for x, _, z in top[::-1]]  # facing -y: the slab's outside is below it
    return pp.load_scene({
        "camera": {"origin": [0.0, 0.6, -4.0], "target": [0.0, 0.0, 0.3], "fov": 45, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"},
                      "glass": {"type": "dielectric", "int_ior": SLAB_IOR, "ext_ior": 1.0}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "glass", "vertices": bottom},
                   {"type": "quad", "material": "glass", "vertices": top},
                   {"type": "quad", "material": "k", "emission": [LE] * 3, "vertices": LIGHT.tolist()}],
        "integrator": {"max_segments": 4},
    })


def _fresnel(ci, eta):
    """fresnel_dielectric of kernels/common/sampling.h"""
    c2 = (ci * ci + eta * eta - 1) / (eta * eta)
    ct = np.sqrt(np.maximum(c2, 0))
    rp = (eta * ci - ct) / (eta * ci + ct)
    rs = (ci - eta * ct) / (ci + eta * ct)
    return np.where(c2 > 0, 0.5 * (rp * rp + rs * rs), 1.0)


def slab_target(cam, u, y):
    """C(u, y) for camera -> floor x1 -> slab bottom x2 -> slab top x3 -> light point y:
    rho/pi cos(theta) (1 - F(x2)) / ior^2 (1 - F(x3)) ior^2 Le g, with g = d omega(x1) / dA(y) through the slab.
    The horizontal reach is r(theta) = a tan(theta) + b tan(theta'), sin(theta) = ior sin(theta') (a: the air
    height, b: the slab's), so g = sin(theta) / (r dr/dtheta)."""
    o, d = camera_rays(cam, u)
    t = -o[1] / d[:, 1]
    x1 = o[None] + t[:, None] * d
    sb = (SLAB_B - o[1]) / d[:, 1]
    pb = o[None] + sb[:, None] * d
    hidden = (sb > 0) & (sb < t) & (np.abs(pb[:, 0]) <= SLAB_W) & (np.abs(pb[:, 2]) <= SLAB_W)
    a, b = SLAB_B + SLAB_LY - SLAB_T, SLAB_T - SLAB_B
    h = y[:, [0, 2]] - x1[:, [0, 2]]
    D = np.hypot(h[:, 0], h[:, 1])
    th = np.arctan(D / (a + b))  # r(th) <= D here; r is increasing and convex: Newton converges
    for _ in range(8):
        tp = np.arcsin(np.sin(th) / SLAB_IOR)
        f = a * np.tan(th) + b * np.tan(tp) - D
        th = np.clip(th - f / (a / np.cos(th) ** 2 + b / np.cos(tp) ** 2 * np.cos(th) / (SLAB_IOR * np.cos(tp))),
                     0.0, np.pi / 2 - 1e-6)
    tp = np.arcsin(np.sin(th) / SLAB_IOR)
    rho = h / np.maximum(D, 1e-300)[:, None]
    x2 = x1.copy()
    x2[:, [0, 2]] += (SLAB_B * np.tan(th))[:, None] * rho
    x2[:, 1] = SLAB_B
    x3 = x2.copy()
    x3[:, [0, 2]] += (b * np.tan(tp))[:, None] * rho
    x3[:, 1] = SLAB_T
    inside = np.all(np.abs(x2[:, [0, 2]]) <= SLAB_W, 1) & np.all(np.abs(x3[:, [0, 2]]) <= SLAB_W, 1)
    drdth = a / np.cos(th) ** 2 + b / np.cos(tp) ** 2 * np.cos(th) / (SLAB_IOR * np.cos(tp))
    g = np.sin(th) / (np.maximum(D, 1e-300) * drdth)
    T = (1 - _fresnel(np.cos(th), SLAB_IOR)) / SLAB_IOR ** 2 * (1 - _fresnel(np.cos(tp), 1 / SLAB_IOR)) * SLAB_IOR ** 2
    ok = (t > 0) & ~hidden & inside & (D > 0)
    c = 0.5 / np.pi * np.cos(th) * T * LE * g
    return np.where(ok, c, 0.0), x1, x2, x3


def slab_exact_samples(cam, n, rng, res, pilot=1_000_000, batch=400_000):
    """rejection sampling of (u, y) with density proportional to C, under a per-pixel envelope: 1.25 x the largest C
    a pilot sample finds in the pixel or its 8 neighbours (every draw is checked against it)"""
    from scipy.ndimage import maximum_filter

    def light_points(k):
        return LIGHT[0] + rng.uniform(0, 1, (k, 1)) * (LIGHT[1] - LIGHT[0]) + rng.uniform(0, 1, (k, 1)) * (LIGHT[3] - LIGHT[0])
    u0 = rng.uniform(0, res, (pilot, 2))
    c0 = slab_target(cam, u0, light_points(pilot))[0]
    pix = lambda u: np.minimum(u.astype(int), res - 1)
    env = np.zeros((res, res))
    p0 = pix(u0)
    np.maximum.at(env, (p0[:, 0], p0[:, 1]), c0)
    env = 1.25 * maximum_filter(env, size=3, mode="nearest")
    prob = (env / env.sum()).ravel()
    out = [[], [], [], [], []]
    got = 0
    while got < n:
        cell = rng.choice(res * res, batch, p=prob)
        u = np.stack([cell // res, cell % res], -1) + rng.uniform(0, 1, (batch, 2))
        y = light_points(batch)
        c, x1, x2, x3 = slab_target(cam, u, y)
        e = env[cell // res, cell % res]
        assert np.all(c < e), "the envelope is too low"
        acc = rng.uniform(0, 1, batch) * e < c
        for lst, arr in zip(out, (u, y, x1, x2, x3)):
            lst.append(arr[acc])
        got += int(acc.sum())
    return [np.concatenate(a)[:n] for a in out]


@functools.lru_cache(maxsize=1)
def _slab_samples(res, P):
    """exact samples of C for the chains and, independent of them, 4 P for the expected histogram (computed once
    for the check and its defect twin)"""
    cam = camera_record(slab_scene(res))[0]
    rng = np.random.default_rng(71)
    return slab_exact_samples(cam, P, rng, res), slab_exact_samples(cam, 4 * P, rng, res)[0]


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


def run_slab_chains(ctx, defines=None, P=60_000):
    res = 32
    sc = slab_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    (u, y, x1, x2, x3), u2 = _slab_samples(res, P)
    v = slab_paths(sc, cam, u, y, x1, x2, x3)
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0), lens="new",
                                                    adapt_alpha="off"), seed=73, defines=defines)
    return u, final, u2, p.stats, res


SCENES["slab"] = run_slab_chains
DEFECT["slab"] = "PMC_TEST_DROP_LINK_DISTANCE"


# ---- (b') E S+ L: the light seen in (reflected by) or through (refracted twice by) the Cornell box's sphere ------
# The seeds hold none (the light through the sphere covers ~0.1 px² of the 128² image, its reflection ~4 px²), so
# the paths are built analytically: numpy finds the raster points whose camera ray reaches the light by the lobe(s).

SPEC_LIGHT_FORMS = {"SL": ((76.0, 82.0, 71.0, 75.5), 32), "SSL": ((82.0, 90.0, 97.0, 101.0), 64)}  # window, 1/step


def cbox_specular_light(geo, cam, u, form):
    """the camera ray through u, reflected (SL) or refracted in and out (SSL) by the sphere, to the light:
    (ok, [sphere vertices], light point)"""
    tris, nrm, light, c, R, ior = geo
    o, d = camera_rays(cam, u)
    t1, _ = _sphere_t(o, d, c, R)
    tq, _ = _nearest_triangle(o, d, tris)
    ok = (t1 > 0) & (t1 < tq)
    x1 = o + np.nan_to_num(t1)[:, None] * d
    n1 = (x1 - c) / R
    if form == "SL":
        w = d - 2 * (d * n1).sum(1)[:, None] * n1
        verts, start = [x1], x1
    else:
        d1, ok1 = _refract(-d, n1, ior)
        _, t2 = _sphere_t(x1, np.nan_to_num(d1), c, R)
        x2 = x1 + np.nan_to_num(t2)[:, None] * np.nan_to_num(d1)
        w, ok2 = _refract(-np.nan_to_num(d1), -(x2 - c) / R, 1.0 / ior)
        ok &= ok1 & ok2
        verts, start = [x1, x2], x2
    t3, i3 = _nearest_triangle(start, np.nan_to_num(w), tris, tmin=1e-3)
    ok &= np.isfinite(t3) & light[np.maximum(i3, 0)]
    return ok, verts, start + np.where(ok, t3, 0.0)[:, None] * np.nan_to_num(w)


def _spec_light_path(ctx, cbox_ds, cbox_path, form):
    """a projected E S+ L path of the form at a raster point u0, and the other raster points (in numpy) whose
    camera ray reaches the light the same way"""
    sc = pp.load_scene(cbox_path)
    cam = camera_record(sc, (128, 128))[0]
    geo = _cbox_geometry(cbox_path)
    (x0, x1_, y0, y1_), k = SPEC_LIGHT_FORMS[form]
    gx, gy = np.arange(x0, x1_, 1 / k) + 0.5 / k, np.arange(y0, y1_, 1 / k) + 0.5 / k
    U = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    ok, verts, lp = cbox_specular_light(geo, cam, U, form)
    assert ok.sum() > 5, f"no E{form} path found in the window"
    U, verts, lp = U[ok], [v[ok] for v in verts], lp[ok]
    i0 = len(U) // 2
    n = len(form) + 1
    v = np.zeros((1, n), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, U[i0:i0 + 1])
    glass = sc.material_index("glass")
    c, R = geo[3], geo[4]
    for j, p in enumerate(verts):
        flags = VTX_SPECULAR | (VTX_REFRACT if form == "SSL" else 0) | (VTX_INSIDE if j == 1 else 0)
        set_vertex(v, j + 1, p[i0:i0 + 1], (p[i0] - c) / R, flags, glass, prim=-1)
    set_vertex(v, n - 1, lp[i0:i0 + 1], (0, -1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("light"), light=0)
    # project onto the kernel's family (a zero move; it re-traces every vertex, prims and records included)
    probe = ReverseProbe(ctx, cbox_ds, v[0], rows=2)
    o = probe.move("probe_lens_new_reverse", U[i0, 0], U[i0, 1], 0, 0)
    assert o[0, 0] == 1 and o[0, 3] == n, o  # the kernel re-traces it to the light, h = n
    proj = probe.moved_path()[:n]
    assert signature(proj) == form
    for j, p in enumerate(verts + [lp]):
        assert np.linalg.norm(proj[j + 1]["p"][:3] - p[i0]) < 0.05, (j, proj[j + 1]["p"], p[i0])
    return proj, U[i0], U


@pytest.mark.parametrize("form", ["SL", "SSL"])
def test_lens_new_moves_specular_light_paths_reversibly(ctx, cbox_ds, cbox_path, form):
    """moves of a built E S+ L path to other raster points whose rays reach the light the same way: possible, every
    vertex but the camera moves, and the reverse move returns the path to 1e-4 of the box size"""
    path, u0, U = _spec_light_path(ctx, cbox_ds, cbox_path, form)
    rng = np.random.default_rng(9)
    probe = ReverseProbe(ctx, cbox_ds, path, rows=2)
    done = 0
    far = U[np.hypot(*(U - u0).T) > 0.02]
    for k in rng.choice(len(far), min(40, len(far)), replace=False):
        d = (far[k] - u0).astype(np.float32)
        o = probe.move("probe_lens_new_reverse", u0[0], u0[1], d[0], d[1])
        if o[0, 0] == 0:
            continue  # numpy's float64 success, the kernel's float32 failure, at the edge of the region
        assert o[0, 0] == 1, f"reverse of a possible move impossible (code {o[0, 0]}, {o[0, 2]})"
        assert o[0, 1] < 1e-4 * 559.2, f"reverse move ends {o[0, 1]:.2e} away from the original path"
        assert abs(o[0, 2]) < 2e-3
        assert o[1, 2] == len(form), o[1]  # every vertex after the camera is new (the light point too)
        done += 1
    assert done >= 0.8 * min(40, len(far)), done


@pytest.mark.parametrize("form", ["SL", "SSL"])
def test_lens_new_chains_move_specular_light_paths(ctx, cbox_ds, cbox_path, form):
    """with pt_classes=() (the emitter class redistributed, not path traced), lens="new" mutates E S+ L chains:
    every mutation is a new-lens proposal, none is unperturbable, a share are accepted and the chains move, and
    they keep their form"""
    path, u0, _ = _spec_light_path(ctx, cbox_ds, cbox_path, form)
    P = 2000
    v = np.repeat(path[None], P, 0)
    u = np.repeat(u0[None], P, 0).astype(np.float32)
    final, p = run_chains(ctx, cbox_ds, v, u, PMCSettings(population=P, mutations=25, radii=(0.15, 2.0), lens="new",
                                                         adapt_alpha="off", pt_classes=()), seed=3, launches=2)
    st = p.stats
    assert st["lens_new_tried"] == st["mutations_tried"] == 50 * P
    assert st["not_perturbable"] == 0
    acc = st["lens_new_accepted"] / st["lens_new_tried"]
    assert acc > 0.01, acc
    assert np.mean(np.hypot(*(final - u).T) > 1e-3) > 0.5
    h = p.population.headers()
    assert np.all(h["n_vertices"] == len(path))
    vs = np.empty(P * ds_maxv(cbox_ds), layout.PATH_VERTEX)
    cl.enqueue_copy(ctx.queue, vs, p.population.verts)
    vs = vs.reshape(P, -1)
    assert all(signature(vs[i, :len(path)]) == form for i in range(P))


def test_slab_target_geometry_matches_finite_differences():
    """the slab's analytic chain factor g = d omega(x1) / dA(y) (in slab_target) against finite differences of the
    direction -> light point map, and Snell's law at the analytic vertices"""
    sc = slab_scene(32)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(3)
    u, y = rng.uniform(8, 32, (4000, 2)), LIGHT[0] + rng.uniform(0, 1, (4000, 1)) * (LIGHT[1] - LIGHT[0]) + rng.uniform(0, 1, (4000, 1)) * (LIGHT[3] - LIGHT[0])
    c, x1, x2, x3 = slab_target(cam, u, y)
    ok = c > 0
    assert ok.sum() > 100
    c, x1, x2, x3, y = c[ok], x1[ok], x2[ok], x3[ok], y[ok]
    unit = lambda w: w / np.linalg.norm(w, axis=-1, keepdims=True)
    w1, w2, w3 = unit(x2 - x1), unit(x3 - x2), unit(y - x3)
    np.testing.assert_allclose(w1, w3, atol=1e-9)  # a parallel slab keeps the direction
    np.testing.assert_allclose(np.hypot(w1[:, 0], w1[:, 2]), SLAB_IOR * np.hypot(w2[:, 0], w2[:, 2]), atol=1e-9)
    a, b = SLAB_B + SLAB_LY - SLAB_T, SLAB_T - SLAB_B

    def reach(w):  # the light point's horizontal offset from x1 for a unit direction w leaving x1
        th = np.arccos(w[..., 1])
        r = a * np.tan(th) + b * np.tan(np.arcsin(np.sin(th) / SLAB_IOR))
        return w[..., [0, 2]] / np.hypot(w[..., 0], w[..., 2])[..., None] * r[..., None]
    e1 = unit(np.cross(w1, [0.0, 0.0, 1.0]))
    e2 = np.cross(w1, e1)
    h = 1e-6
    da = (reach(unit(w1 + h * e1)) - reach(unit(w1 - h * e1))) / (2 * h)
    db = (reach(unit(w1 + h * e2)) - reach(unit(w1 - h * e2))) / (2 * h)
    g_fd = 1.0 / np.abs(da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0])
    ct = w1[:, 1]
    T = (1 - _fresnel(ct, SLAB_IOR)) * (1 - _fresnel(np.sqrt(1 - (1 - ct ** 2) / SLAB_IOR ** 2), 1 / SLAB_IOR))
    np.testing.assert_allclose(c, 0.5 / np.pi * ct * T * LE * g_fd, rtol=1e-5)
