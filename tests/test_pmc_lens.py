"""Veach's lens and caustics perturbations (kernels/pmc/perturb_lens_veach.h, perturb_caustic_veach.h): three checks that fail when its transition density is wrong.

(a) >= 10^6 proposals from one fixed path, histogrammed over the pixel offset, match the density T the
    code reports (χ²);
(b) the reverse move from the proposal returns the original path (to 1e-4 of the scene scale), and the
    target ratios of the two moves multiply to 1;
(c) chains started from exact samples of the target in an analytic scene (a floor lit by a small area
    light: paths E D L) keep the target's distribution after many mutations (χ² on the pixel histogram).
"""
import math

import numpy as np
import pyopencl as cl
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc import layout
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings, Population
from pyrender_pmc.program import get_program
from pyrender_pmc.scene.device import DeviceScene, camera_record

VTX_CAMERA, VTX_DIFFUSE, VTX_SPECULAR, VTX_EMITTER, VTX_REFRACT = 1, 2, 4, 8, 16
MAXV = 33
DEFINES = {"MAX_PATH_VERTICES": MAXV}


def seed_paths(ds, n=8192, seed=3):
    """n seed paths of the scene (the PMC seed kernel, nothing split off), as (vertices (n, MAXV), headers (n,))."""
    pop = Population(ds, n, seed, 1)
    W, H = ds.width, ds.height
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(0, W, n), rng.uniform(0, H, n)], -1).astype(np.float32)
    pop.record(pos, np.arange(n, dtype=np.uint64), np.ones(n, np.float32), 0, 0, np.arange(n, dtype=np.int32))
    v = np.empty(n * ds_maxv(ds), layout.PATH_VERTEX)
    cl.enqueue_copy(ds.ctx.queue, v, pop.verts)
    h = pop.headers()
    return v.reshape(n, ds_maxv(ds)), h


def ds_maxv(ds):
    return int(ds.info["max_segments"][0]) + 1


def find_path(v, h, signature):
    """first path whose vertex flags (after the camera) match the signature string of D/S/L letters"""
    for i in range(len(h)):
        n = h["n_vertices"][i]
        if n != len(signature) + 1:
            continue
        f = v[i, 1:n]["flags"]
        sig = "".join("L" if (x & VTX_EMITTER) else ("S" if (x & VTX_SPECULAR) else "D") for x in f)
        if sig == signature:
            return v[i, :n].copy(), float(h["pixel_x"][i]), float(h["pixel_y"][i])
    raise AssertionError(f"no seed path of form E{signature}")


@pytest.fixture(scope="module")
def cbox_ds(ctx, cbox_path):
    sc = pp.load_scene(cbox_path)
    sc.max_segments = MAXV - 1
    return DeviceScene(sc, ctx, resolution=(128, 128))


@pytest.fixture(scope="module")
def cbox_seeds(cbox_ds):
    return seed_paths(cbox_ds)


def _buf(ctx, a, rw=False):
    mf = cl.mem_flags
    return cl.Buffer(ctx.context, (mf.READ_WRITE if rw else mf.READ_ONLY) | mf.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(a))


def _path_buf(ctx, path):
    pad = np.zeros(MAXV, layout.PATH_VERTEX)
    pad[:len(path)] = path
    return _buf(ctx, pad)


def _reverse_probe(ctx, path, out_bytes):
    """the probe program, the stored path x, two path buffers (y, then back to z) and an output buffer"""
    prg = get_program(ctx, "testing/pmc_probe.cl", DEFINES)
    size = MAXV * layout.PATH_VERTEX.itemsize
    rw = cl.mem_flags.READ_WRITE
    return (prg, _path_buf(ctx, path), cl.Buffer(ctx.context, rw, size), cl.Buffer(ctx.context, rw, size),
            cl.Buffer(ctx.context, cl.mem_flags.WRITE_ONLY, out_bytes))


RADII = np.array([5.0, 10.0, 50.0], np.float32)
ALPHA = np.array([0.5, 0.3, 0.2])


@pytest.mark.parametrize("signature", ["DL", "SSDL"])
@pytest.mark.statistical
def test_lens_proposals_match_reported_density(ctx, cbox_ds, cbox_seeds, signature):
    path, px, py = find_path(*cbox_seeds, signature)
    n = 1_000_000
    prg = get_program(ctx, "testing/pmc_probe.cl", DEFINES)
    cdf = np.cumsum(ALPHA).astype(np.float32)
    cdf[-1] = 1
    # scratch for the retraced prefixes: process in chunks so its size stays small
    out = np.empty((n, 4), np.float32)
    chunk = 1 << 17
    scratch = cl.Buffer(ctx.context, cl.mem_flags.READ_WRITE, chunk * MAXV * layout.PATH_VERTEX.itemsize)
    xb = _path_buf(ctx, path)
    rb, cb = _buf(ctx, RADII), _buf(ctx, cdf)  # named: buffers must outlive the launches (PoCL frees at release)
    for k in range(0, n, chunk):
        m = min(chunk, n - k)
        part = cl.Buffer(ctx.context, cl.mem_flags.WRITE_ONLY, m * 16)
        prg.probe_lens_proposals(ctx.queue, (m,), None, *cbox_ds.args(), np.uint32(1000 + k), xb, np.float32(px),
                                 np.float32(py), np.int32(len(path)), rb, cb, np.int32(3), np.int32(m), scratch, part)
        cl.enqueue_copy(ctx.queue, out[k:k + m], part)
    dx, dy, T = out[:, 0].astype(np.float64), out[:, 1].astype(np.float64), out[:, 2].astype(np.float64)
    r = np.hypot(dx, dy)
    phi = np.arctan2(dy, dx)
    # bins: log r with edges at every component radius (T r^2 is constant between them), 8 angle bins
    bounds = np.log(np.concatenate([[0.1], RADII]))
    lr_edges = np.unique(np.concatenate([np.linspace(a, b, 9) for a, b in zip(bounds[:-1], bounds[1:])]))
    ph_edges = np.linspace(-np.pi, np.pi, 9)
    hist, _, _ = np.histogram2d(np.log(r), phi, bins=[lr_edges, ph_edges])
    # expected counts from the REPORTED density: integrate T over each cell (T r^2 constant in log r)
    lr_mid = 0.5 * (lr_edges[1:] + lr_edges[:-1])
    idx = np.clip(np.searchsorted(lr_edges, np.log(r)) - 1, 0, len(lr_mid) - 1)
    Tr2 = np.zeros(len(lr_mid))
    for b in range(len(lr_mid)):
        sel = idx == b
        assert sel.any()
        vals = T[sel] * r[sel] ** 2
        assert np.allclose(vals, vals[0], rtol=1e-3)  # the reported density depends on r as 1/r^2 within a bin
        Tr2[b] = vals[0]
    cell = Tr2[:, None] * np.diff(lr_edges)[:, None] * np.diff(ph_edges)[None, :]
    assert abs(cell.sum() - 1) < 1e-3  # the reported density integrates to one
    exp = cell * n
    chi2 = float(((hist - exp) ** 2 / exp).sum())
    p = stats.chi2.sf(chi2, hist.size - 1)
    assert p > 1e-3, f"chi2 {chi2:.1f} over {hist.size} cells (p = {p:.2e})"
    # every proposal has a ratio (>= 0) or is impossible (-1); none is NaN
    assert np.all(np.isfinite(out[:, 3]))


@pytest.mark.parametrize("signature", ["DL", "SSDL", "DDL"])
def test_lens_reverse_move_returns_the_path(ctx, cbox_ds, cbox_seeds, signature):
    path, px, py = find_path(*cbox_seeds, signature)
    prg, xb, yb, zb, ob = _reverse_probe(ctx, path, out_bytes=16)
    rng = np.random.default_rng(5)
    done = 0
    scale = 559.2  # the box's size
    for _ in range(200):
        d = rng.uniform(-1.5, 1.5, 2).astype(np.float32)
        prg.probe_lens_reverse(ctx.queue, (1,), None, *cbox_ds.args(), xb, np.float32(px), np.float32(py),
                               np.int32(len(path)), d[0], d[1], yb, zb, ob)
        o = np.empty(4, np.float32)
        cl.enqueue_copy(ctx.queue, o, ob)
        assert o[3] == signature.index("D") + 1  # l, the first non-specular vertex
        if o[0] == 0:
            continue  # the forward move itself was impossible (blocked or vertex type changed)
        assert o[0] == 1, "the reverse of a possible move must be possible"
        assert o[1] < 1e-4 * scale, f"reverse move ends {o[1]:.2e} away from the original path"
        assert abs(o[2]) < 1e-3
        done += 1
    assert done > 50


# ---- (c) invariance of the target in an analytic scene -------------------------------------------------

LIGHT = np.array([[0.5, 2.0, -0.5], [0.5, 2.0, 0.5], [-0.5, 2.0, 0.5], [-0.5, 2.0, -0.5]])  # faces -y
LE = 5.0


def floor_scene(res):
    return pp.load_scene({
        "camera": {"origin": [0.0, 2.5, -3.5], "target": [0.0, 0.0, 0.3], "fov": 45, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "k", "emission": [LE] * 3, "vertices": LIGHT.tolist()}],
        "integrator": {"max_segments": 2},
    })


def camera_rays(cam, u):
    o = cam["origin"][:3].astype(np.float64)
    f, r, up = (cam[k][:3].astype(np.float64) for k in ("forward", "right", "up"))
    t, a = float(cam["tan_half_fov"]), float(cam["aspect"])
    W, H = int(cam["width"]), int(cam["height"])
    d = f[None] + ((2 * u[:, 0] / W - 1) * t * a)[:, None] * r[None] + ((1 - 2 * u[:, 1] / H) * t)[:, None] * up[None]
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def target(cam, u, y):
    """C(u, y) = rho/pi |cos_1| |cos_y| / d^2 Le for the path camera -> floor -> light point y"""
    o, d = camera_rays(cam, u)
    t = -o[1] / d[:, 1]
    x1 = o[None] + t[:, None] * d
    w = y - x1
    d2 = np.sum(w * w, axis=1)
    w /= np.sqrt(d2)[:, None]
    cos1 = np.abs(w[:, 1])
    cosy = np.abs(w[:, 1])
    ok = (t > 0) & (w[:, 1] > 0)
    return np.where(ok, 0.5 / np.pi * cos1 * cosy / d2 * LE, 0.0), x1


def exact_samples(cam, n, rng, res):
    """rejection sampling of (u, y) with density ∝ C on image x light"""
    out_u, out_y, out_x = [], [], []
    u0 = rng.uniform(0, res, (200000, 2))
    y0 = LIGHT[0] + rng.uniform(0, 1, (200000, 1)) * (LIGHT[1] - LIGHT[0]) + rng.uniform(0, 1, (200000, 1)) * (LIGHT[3] - LIGHT[0])
    cmax = 1.2 * target(cam, u0, y0)[0].max()
    got = 0
    while got < n:
        u = rng.uniform(0, res, (400000, 2))
        y = LIGHT[0] + rng.uniform(0, 1, (400000, 1)) * (LIGHT[1] - LIGHT[0]) + rng.uniform(0, 1, (400000, 1)) * (LIGHT[3] - LIGHT[0])
        c, x1 = target(cam, u, y)
        assert c.max() < cmax
        acc = rng.uniform(0, cmax, c.size) < c
        out_u.append(u[acc]); out_y.append(y[acc]); out_x.append(x1[acc])
        got += int(acc.sum())
    return np.concatenate(out_u)[:n], np.concatenate(out_y)[:n], np.concatenate(out_x)[:n]


def set_camera_vertex(v, cam, u):
    """vertex 0 of stored paths (P, n): the camera, with the unit ray direction through raster points u"""
    o, d = camera_rays(cam, u)
    v[:, 0]["p"][:, :3] = o
    v[:, 0]["ng"][:, :3] = cam["forward"][:3]
    v[:, 0]["ns"][:, :3] = d
    v[:, 0]["flags"] = VTX_CAMERA
    v[:, 0]["prim"] = v[:, 0]["material"] = v[:, 0]["light"] = -1


def set_vertex(v, j, p, normal, flags, material, prim=0, light=-1):
    v[:, j]["p"][:, :3] = p
    v[:, j]["ng"][:, :3] = v[:, j]["ns"][:, :3] = normal
    v[:, j]["flags"] = flags
    v[:, j]["material"] = material
    v[:, j]["prim"] = prim
    v[:, j]["light"] = light


def run_chains(ctx, ds, v, u, settings, seed, defines=None, launches=4):
    """Run `launches` x K mutations of every stored path (P, n) from raster points u, without deposits;
    returns the final raster points and the PMCERE (its statistics)."""
    P, n = v.shape
    p = PMCERE(ds, settings, seed=seed, defines=defines)
    h = np.zeros(P, layout.PATH_HEADER)
    h["pixel_x"], h["pixel_y"] = u[:, 0], u[:, 1]
    h["n_vertices"] = n
    h["R"] = 1
    p.population.load_paths(v, h)
    p.members["alive"] = 1
    p.members["multiplier"] = 1
    p.members["chain_id_lo"] = np.arange(P)
    p.e_d = 0.0
    p.write_alpha()
    for _ in range(launches):
        p.mutate()
    p.finish_stats()
    h = p.population.headers()
    return np.stack([h["pixel_x"], h["pixel_y"]], -1), p


def floor_paths(sc, cam, u, y, x1):
    """stored paths camera -> floor point x1 -> light point y (P, 3) of the floor scene, raster points u"""
    v = np.zeros((len(u), 3), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, u)
    set_vertex(v, 1, x1, (0, 1, 0), VTX_DIFFUSE, sc.material_index("floor"))
    set_vertex(v, 2, y, (0, -1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("k"), prim=2, light=0)
    return v


def run_invariance_chains(ctx, defines=None):
    """final pixel positions of 100k chains started at exact samples, after 100 lens mutations each"""
    res = 32
    sc = floor_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(17)
    P = 100_000
    u, y, x1 = exact_samples(cam, P, rng, res)
    v = floor_paths(sc, cam, u, y, x1)
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0),
                                                    adapt_alpha="off"), seed=9, defines=defines)
    acc = p.stats["mutations_accepted"] / p.stats["mutations_tried"]
    u2, _, _ = exact_samples(cam, 4 * P, rng, res)
    return u, final, u2, acc, res


def _final_chi2(u, final, u2, res):
    P = len(u)
    bins = [np.linspace(0, res, 9)] * 2
    h1, _, _ = np.histogram2d(final[:, 0], final[:, 1], bins=bins)
    # expected counts from a second, independent exact sample set (4x larger; its noise is in the variance)
    he, _, _ = np.histogram2d(u2[:, 0], u2[:, 1], bins=bins)
    e = he / he.sum() * P
    m = e > 5
    chi2 = float(((h1[m] - e[m]) ** 2 / (e[m] + e[m] / 4)).sum())
    return chi2, stats.chi2.sf(chi2, m.sum() - 1), int(m.sum())


@pytest.mark.statistical
def test_lens_chains_keep_the_target_distribution(ctx):
    u, final, u2, acc, res = run_invariance_chains(ctx)
    assert 0.2 < acc < 0.99  # the chains really moved
    assert np.median(np.hypot(*(final - u).T)) > 1.0
    chi2, p, cells = _final_chi2(u, final, u2, res)
    assert p > 1e-3, f"after 100 mutations: chi2 {chi2:.1f} over {cells} cells (p = {p:.2e})"


@pytest.mark.statistical
def test_invariance_check_detects_a_wrong_target(ctx):
    """The same check on a kernel whose target drops the connection edge's geometry term fails."""
    u, final, u2, acc, res = run_invariance_chains(ctx, defines={"PMC_TEST_DROP_EDGE_GEOMETRY": 1})
    chi2, p, cells = _final_chi2(u, final, u2, res)
    assert p < 1e-6, f"a wrong target was not detected: chi2 {chi2:.1f} over {cells} cells"


# ---- the caustics perturbation: (c) in an analytic scene with a planar mirror ---------------------------

MIRROR_Y = 3.0
CLIGHT = np.array([[-0.25, 1.0, 0.25], [0.25, 1.0, 0.25], [0.25, 1.0, -0.25], [-0.25, 1.0, -0.25]])  # faces +y


def mirror_scene(res):
    return pp.load_scene({
        "camera": {"origin": [0.0, 2.0, -4.0], "target": [0.0, 0.0, 0.5], "fov": 40, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"},
                      "mirror": {"type": "mirror", "reflectance": [0.9, 0.9, 0.9]}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "mirror",
                    "vertices": [[-2, MIRROR_Y, -2], [2, MIRROR_Y, -2], [2, MIRROR_Y, 2], [-2, MIRROR_Y, 2]]},
                   {"type": "quad", "material": "k", "emission": [LE] * 3, "vertices": CLIGHT.tolist()}],
        "integrator": {"max_segments": 3},
    })


def test_mirror_scene_windings():
    n = np.cross(CLIGHT[1] - CLIGHT[0], CLIGHT[2] - CLIGHT[0])
    assert n[1] > 0 and n[0] == 0 and n[2] == 0


def caustic_target(cam, u, y):
    """C(u, y) for camera -> floor x1 -> mirror m -> light point y (light faces +y, toward the mirror):
    rho/pi |cos_1| * 0.9 * |cos_y| / L^2 * Le with L the unfolded length, 0 when the mirror point misses
    the mirror or the light quad blocks the segment x1 -> m"""
    o, d = camera_rays(cam, u)
    t = -o[1] / d[:, 1]
    x1 = o[None] + t[:, None] * d
    ystar = y.copy()
    ystar[:, 1] = 2 * MIRROR_Y - y[:, 1]
    w = ystar - x1
    L2 = np.sum(w * w, axis=1)
    w /= np.sqrt(L2)[:, None]
    s = (MIRROR_Y - x1[:, 1]) / w[:, 1]
    m = x1 + s[:, None] * w
    on_mirror = (np.abs(m[:, 0]) <= 2) & (np.abs(m[:, 2]) <= 2)
    s1 = (1.0 - x1[:, 1]) / w[:, 1]  # the light plane y = 1 on the way up
    b = x1 + s1[:, None] * w
    blocked = (np.abs(b[:, 0]) <= 0.25) & (np.abs(b[:, 2]) <= 0.25)
    # the camera must see x1 (the light quad could hide it)
    s2 = (1.0 - o[1]) / d[:, 1]
    bc = o[None] + s2[:, None] * d
    hidden = (s2 > 0) & (s2 < t) & (np.abs(bc[:, 0]) <= 0.25) & (np.abs(bc[:, 2]) <= 0.25)
    ok = (t > 0) & (w[:, 1] > 0) & on_mirror & ~blocked & ~hidden
    c = 0.5 / np.pi * np.abs(w[:, 1]) * 0.9 * np.abs(w[:, 1]) / L2 * LE
    return np.where(ok, c, 0.0), x1, m


def caustic_exact_samples(cam, n, rng, res, target=None):
    """rejection sampling of (u, y) with density ∝ target (default caustic_target) on image x light;
    returns u, y, x1, mirror point"""
    target = caustic_target if target is None else target

    def draw(k):
        u = rng.uniform(0, res, (k, 2))
        y = CLIGHT[0] + rng.uniform(0, 1, (k, 1)) * (CLIGHT[1] - CLIGHT[0]) + rng.uniform(0, 1, (k, 1)) * (CLIGHT[3] - CLIGHT[0])
        return u, y
    u0, y0 = draw(400000)
    cmax = 1.2 * target(cam, u0, y0)[0].max()
    out = [[], [], [], []]
    got = 0
    while got < n:
        u, y = draw(400000)
        c, x1, m = target(cam, u, y)
        assert c.max() < cmax
        acc = rng.uniform(0, cmax, c.size) < c
        for lst, arr in zip(out, (u, y, x1, m)):
            lst.append(arr[acc])
        got += int(acc.sum())
    return [np.concatenate(a)[:n] for a in out]


def run_caustic_chains(ctx, defines=None, P=100_000):
    res = 32
    sc = mirror_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(23)
    u, y, x1, m = caustic_exact_samples(cam, P, rng, res)
    v = np.zeros((P, 4), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, u)
    set_vertex(v, 1, x1, (0, 1, 0), VTX_DIFFUSE, sc.material_index("floor"))
    set_vertex(v, 2, m, (0, -1, 0), VTX_SPECULAR, sc.material_index("mirror"), prim=2)  # its winding faces -y
    set_vertex(v, 3, y, (0, 1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("k"), prim=4, light=0)
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0),
                                                    adapt_alpha="off", perturbations=("caustic",)),
                          seed=29, defines=defines)
    acc = p.stats["caustic_accepted"] / max(p.stats["caustic_tried"], 1)
    u2 = caustic_exact_samples(cam, 4 * P, rng, res)[0]
    return u, final, u2, acc, res, p.stats


@pytest.mark.statistical
def test_caustic_chains_keep_the_target_distribution(ctx):
    u, final, u2, acc, res, st = run_caustic_chains(ctx)
    assert st["caustic_tried"] == st["mutations_tried"]  # every path had the caustic form E D S L
    assert 0.2 < acc < 0.99, acc
    assert np.median(np.hypot(*(final - u).T)) > 1.0
    chi2, p, cells = _final_chi2(u, final, u2, res)
    assert p > 1e-3, f"after 100 caustic mutations: chi2 {chi2:.1f} over {cells} cells (p = {p:.2e})"


@pytest.mark.statistical
def test_caustic_invariance_check_detects_a_wrong_jacobian(ctx):
    u, final, u2, acc, res, st = run_caustic_chains(ctx, defines={"PMC_TEST_DROP_CAUSTIC_JACOBIAN": 1})
    chi2, p, cells = _final_chi2(u, final, u2, res)
    assert p < 1e-6, f"a wrong Jacobian was not detected: chi2 {chi2:.1f} over {cells} cells"


# ---- the caustics perturbation: (a) proposals vs the reported density, (b) reverse moves --------------

@pytest.mark.statistical
def test_caustic_proposals_match_reported_density(ctx, cbox_ds, cbox_seeds):
    """Angles of 10^6 proposals from a fixed E D S S L path (floor <- sphere <- light) against the
    density the code reports (caustic_density: the mixture over the path's scaled angle ranges)."""
    path, px, py = find_path(*cbox_seeds, "DSSL")
    n, chunk = 1_000_000, 1 << 16
    prg = get_program(ctx, "testing/pmc_probe.cl", DEFINES)
    cdf = np.cumsum(ALPHA).astype(np.float32)
    cdf[-1] = 1
    xb, rb, cb = _path_buf(ctx, path), _buf(ctx, RADII), _buf(ctx, cdf)
    scratch = cl.Buffer(ctx.context, cl.mem_flags.READ_WRITE, chunk * MAXV * layout.PATH_VERTEX.itemsize)
    out = np.empty((n, 4), np.float32)
    for k in range(0, n, chunk):
        m = min(chunk, n - k)
        part = cl.Buffer(ctx.context, cl.mem_flags.WRITE_ONLY, m * 16)
        prg.probe_caustic_proposals(ctx.queue, (m,), None, *cbox_ds.args(), np.uint32(77 + k), xb,
                                    np.int32(len(path)), rb, cb, np.int32(3), np.int32(m), scratch, part)
        cl.enqueue_copy(ctx.queue, out[k:k + m], part)
    theta = out[:, 2].astype(np.float64)
    # the path's angle scale, from the same formula as the kernel (rad per pixel * lengthE / lengthL)
    P = path["p"][:, :3].astype(np.float64)
    cam = cbox_ds.camera[0]
    rpp = min(2 * math.atan(float(cam["tan_half_fov"])) / int(cam["height"]),
              2 * math.atan(float(cam["tan_half_fov"]) * float(cam["aspect"])) / int(cam["width"]))
    scale = rpp * np.linalg.norm(P[1] - P[0]) / sum(np.linalg.norm(P[i + 1] - P[i]) for i in range(1, 4))
    bounds = np.log(np.concatenate([[0.1], RADII]) * scale)
    edges = np.unique(np.concatenate([np.linspace(a, b, 9) for a, b in zip(bounds[:-1], bounds[1:])]))
    hist, _ = np.histogram(np.log(theta), bins=edges)
    # reported density per solid angle p(theta) / (2 pi sin theta): per unit log-theta it is
    # sum_c alpha_c [in range] / ln(d_c / 0.1), constant within each bin
    lnr = np.log(RADII / 0.1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    per_log = np.array([sum(ALPHA[c] / lnr[c] for c in range(3) if bounds[0] <= t <= bounds[c + 1]) for t in mid])
    exp = per_log * np.diff(edges) * n
    assert abs(exp.sum() / n - 1) < 1e-6
    chi2 = float(((hist - exp) ** 2 / exp).sum())
    p = stats.chi2.sf(chi2, hist.size - 1)
    assert p > 1e-3, f"chi2 {chi2:.1f} over {hist.size} bins (p = {p:.2e})"
    assert (out[:, 3] == 1).mean() > 0.3  # most proposals are possible paths


def test_caustic_reverse_move_returns_the_path(ctx, cbox_ds, cbox_seeds):
    path, px, py = find_path(*cbox_seeds, "DSSL")
    prg, xb, yb, zb, ob = _reverse_probe(ctx, path, out_bytes=48)
    rng = np.random.default_rng(8)
    done = 0
    for _ in range(200):
        th, ph = rng.uniform(1e-4, 5e-3), rng.uniform(0, 2 * np.pi)
        prg.probe_caustic(ctx.queue, (1,), None, *cbox_ds.args(), xb, np.int32(len(path)), np.float32(th),
                          np.float32(ph), yb, zb, ob)
        o = np.empty((3, 4), np.float32)
        cl.enqueue_copy(ctx.queue, o, ob)
        assert o[1, 3] == 4  # j1: the light vertex
        if o[0, 0] != 1:
            continue
        assert o[2, 0] == 1, "the reverse of a possible caustic move must be possible"
        assert o[2, 1] < 1e-4 * 559.2, f"reverse move ends {o[2, 1]:.2e} away"
        assert abs(o[2, 2]) < 2e-3
        done += 1
    assert done > 50


# ---- the path-space device functions of scene.h on stored paths ----------------------------------------

def _connect_bounce_probe(ctx, ds, path):
    """rows of probe_connect_bounce (kernels/testing/pmc_probe.cl) for one stored path"""
    prg = get_program(ctx, "testing/pmc_probe.cl", DEFINES)
    xb = _path_buf(ctx, path)
    ob = cl.Buffer(ctx.context, cl.mem_flags.WRITE_ONLY, 16 * (MAXV + 2))
    prg.probe_connect_bounce(ctx.queue, (1,), None, *ds.args(), xb, np.int32(len(path)), ob)
    o = np.empty((MAXV + 2, 4), np.float32)
    cl.enqueue_copy(ctx.queue, o, ob)
    return o


@pytest.mark.parametrize("signature", ["DL", "DDL"])
def test_connect_equals_path_colour_times_edge_geometry(ctx, cbox_ds, cbox_seeds, signature):
    """connect(x1 -> x2) on a stored E D (D|L) path = f_1 |cos_s1| |cos_g2| / d^2 f_2 (or Le), the same
    factors the target C uses (its colour times the changed edge's geometry); on a D L path it is the
    whole of C."""
    path, _, _ = find_path(*cbox_seeds, signature)
    o = _connect_bounce_probe(ctx, cbox_ds, path)
    assert o[0, :3].max() > 0
    if signature == "DL":
        np.testing.assert_allclose(o[0, :3], o[1, :3], rtol=1e-4)
    else:  # connect stops at x2's BSDF; C goes on: the ratio is x2's outgoing shading cosine times Le
        x2, x3 = path[2], path[3]
        w = x3["p"][:3].astype(np.float64) - x2["p"][:3]
        cos_s2 = abs(np.dot(x2["ns"][:3], w / np.linalg.norm(w)))
        le = cbox_ds.lights["radiance"][x3["light"], :3]
        np.testing.assert_allclose(o[1, :3] / o[0, :3], cos_s2 * le, rtol=1e-4)


def test_bounce_follows_the_stored_specular_chain(ctx, cbox_ds, cbox_seeds):
    """bounce() through each stored specular vertex of an E S S D L path (through the glass sphere), with the
    recorded lobe, points at the next stored vertex, and its throughput is the vertex's colour."""
    path, _, _ = find_path(*cbox_seeds, "SSDL")
    o = _connect_bounce_probe(ctx, cbox_ds, path)
    checked = o[3:5]  # vertices 1 and 2 are the sphere's
    assert np.all(checked[:, 3] == 1)
    assert np.all(checked[:, 0] > 1 - 1e-5), checked[:, 0]
    assert np.all(checked[:, 1] < 1e-5)
