"""What the perturbation tests share (tests/test_pmc_lens.py, tests/test_pmc_lens_new.py, tests/test_pmc_exact.py).

Stored paths and the probe kernels of kernels/testing/pmc_probe.cl: the Cornell box at 128 x 128 (cbox_ds, a
fixture: import it into the test module), its seed paths and a path of a given S/D form, the probe program
(pmc_probe), the proposal probes' chunked launch (run_proposals) and the move probes' launch (ReverseProbe).

Analytic scenes with exact samples of the target C: a floor under a small area light (paths E D L) and the same
floor under a planar mirror (the caustic E D S L); stored paths built from the samples (floor_start, floor_paths,
mirror_paths), chains run on them without deposits (run_chains), and the chi^2 of the chains' final pixel histogram
against an independent exact sample (final_chi2).
"""
import numpy as np
import pyopencl as cl
import pytest
from scipy import stats

import pyrender_pmc as pp
from pyrender_pmc import layout
from pyrender_pmc.integrators.pmc import PMCERE, Population
from pyrender_pmc.scene.device import DeviceScene, camera_record
from pyrender_pmc.testing.probe import Probe

# PathVertex.flags (kernels/common/types.h)
VTX_CAMERA, VTX_DIFFUSE, VTX_SPECULAR, VTX_EMITTER, VTX_REFRACT, VTX_INSIDE = 1, 2, 4, 8, 16, 32
MAXV = 33
DEFINES = {"MAX_PATH_VERTICES": MAXV}
PROBES = "testing/pmc_probe.cl"


# ---- stored paths of the Cornell box --------------------------------------------------------------------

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
    """the vertex slots per stored path of the device scene"""
    return int(ds.info["max_segments"][0]) + 1


def signature(path):
    """the S/D/L form of a stored path after its camera vertex"""
    return "".join("L" if (f & VTX_EMITTER) else ("S" if (f & VTX_SPECULAR) else "D") for f in path["flags"][1:])


def find_paths(v, h, sig, margin=0.0, res=128, count=1):
    """up to `count` seed paths of the form E<sig> whose raster point is at least `margin` inside the image, as
    (vertices, px, py)"""
    out = []
    for i in range(len(h)):
        n = h["n_vertices"][i]
        if n != len(sig) + 1 or signature(v[i, :n]) != sig:
            continue
        px, py = float(h["pixel_x"][i]), float(h["pixel_y"][i])
        if min(px, py, res - px, res - py) < margin:
            continue
        out.append((v[i, :n].copy(), px, py))
        if len(out) == count:
            break
    if not out:
        raise AssertionError(f"no seed path of form E{sig}")
    return out


def find_path(v, h, sig):
    """the first seed path of the form E<sig>, as (vertices, px, py)"""
    return find_paths(v, h, sig)[0]


@pytest.fixture(scope="module")
def cbox_ds(ctx, cbox_path):
    """the Cornell box at 128 x 128 with paths up to MAXV vertices"""
    sc = pp.load_scene(cbox_path)
    sc.max_segments = MAXV - 1
    return DeviceScene(sc, ctx, resolution=(128, 128))


def pmc_probe(ctx, defines=None):
    """the probe program kernels/testing/pmc_probe.cl (paths of up to MAXV vertices; extra `defines`)"""
    return Probe(ctx, PROBES, {**DEFINES, **(defines or {})})


def path_buf(probe, path):
    """a stored path as a device buffer of MAXV vertices (zero padded)"""
    pad = np.zeros(MAXV, layout.PATH_VERTEX)
    pad[:len(path)] = path
    return probe.buf(pad)


class ReverseProbe:
    """A move probe of pmc_probe.cl (arguments: the stored path x, its own, then y, z and the output) on one
    stored path: the move of x into y, then back into z; `rows` float4 of output."""

    def __init__(self, ctx, ds, path, rows):
        self.probe, self.ds, self.n, self.rows = pmc_probe(ctx), ds, len(path), rows
        size = MAXV * layout.PATH_VERTEX.itemsize
        rw = cl.mem_flags.READ_WRITE
        self.x = path_buf(self.probe, path)
        self.y, self.z = cl.Buffer(ctx.context, rw, size), cl.Buffer(ctx.context, rw, size)

    def run(self, kernel, *args):
        """launch `kernel` on one work item; returns its output (rows, 4)"""
        return self.probe.run(kernel, 1, (self.rows, 4), np.float32, *self.ds.args(), self.x, *args, self.y, self.z)

    def move(self, kernel, px, py, dx, dy):
        """a lens probe (its own arguments px, py, n_v, dx, dy): x at raster point (px, py) moved by (dx, dy), back"""
        return self.run(kernel, np.float32(px), np.float32(py), np.int32(self.n), np.float32(dx), np.float32(dy))

    def moved_path(self):
        """y, the path the last move made (MAXV vertices)"""
        v = np.empty(MAXV, layout.PATH_VERTEX)
        cl.enqueue_copy(self.probe.q, v, self.y)
        return v


def mixture_cdf(alpha):
    """the cumulative alpha buffer of the kernels (float32, inclusive, last entry exactly 1)"""
    cdf = np.cumsum(alpha).astype(np.float32)
    cdf[-1] = 1
    return cdf


def run_proposals(ctx, ds, kernel, path, px, py, radii, alpha, n, chunk, seed, rows=1, extra=(), defines=None,
                  scratch=None):
    """out (n, rows, 4) of n proposals of the probe `kernel` (PROPOSAL_PROBE_PARAMS of pmc_probe.cl) from the
    stored path at raster point (px, py) with the mixture (radii, alpha), launched `chunk` work items at a time
    (the chunk from proposal k draws from the test stream seed + k); `extra` are the kernel's own arguments,
    `scratch` a buffer for the chunk's proposal paths (its last chunk's paths stay there)."""
    probe = pmc_probe(ctx, defines)
    xb, rb, cb = path_buf(probe, path), probe.buf(np.asarray(radii, np.float32)), probe.buf(mixture_cdf(alpha))
    if scratch is None:
        scratch = cl.Buffer(ctx.context, cl.mem_flags.READ_WRITE, chunk * MAXV * layout.PATH_VERTEX.itemsize)
    out = np.empty((n, rows, 4), np.float32)
    for k in range(0, n, chunk):
        m = min(chunk, n - k)
        out[k:k + m] = probe.run(kernel, m, (m, rows, 4), np.float32, *ds.args(), np.uint32(seed + k), xb,
                                 np.float32(px), np.float32(py), np.int32(len(path)), rb, cb, np.int32(len(radii)),
                                 np.int32(m), *extra, scratch)
    return out


# ---- analytic scenes: a floor under a small light, and under a planar mirror ---------------------------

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


def camera_project(cam, p):
    """raster points of world points p (the inverse of camera_rays) and the unit directions eye -> p"""
    o = cam["origin"][:3].astype(np.float64)
    f, r, up = (cam[k][:3].astype(np.float64) for k in ("forward", "right", "up"))
    t, a = float(cam["tan_half_fov"]), float(cam["aspect"])
    W, H = int(cam["width"]), int(cam["height"])
    d = p - o
    z = d @ f
    u = np.stack([((d @ r) / z / (t * a) + 1) * W / 2, (1 - (d @ up) / z / t) * H / 2], -1)
    return u, d / np.linalg.norm(d, axis=-1, keepdims=True)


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


def floor_start(ctx, P, seed, res=32):
    """the floor scene (res x res) on the device and P stored paths E D L at exact samples of C: (ds, cam, rng, u,
    paths); rng (default_rng(seed)) goes on from the samples, for an independent reference sample"""
    sc = floor_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(seed)
    u, y, x1 = exact_samples(cam, P, rng, res)
    return ds, cam, rng, u, floor_paths(sc, cam, u, y, x1)


def final_chi2(u, final, u2, res):
    """chi^2, p and cell count of the final raster points of chains started at exact samples u, against the
    histogram of an independent exact sample u2 (4x larger)"""
    P = len(u)
    bins = [np.linspace(0, res, 9)] * 2
    h1, _, _ = np.histogram2d(final[:, 0], final[:, 1], bins=bins)
    # expected counts from a second, independent exact sample set (4x larger; its noise is in the variance)
    he, _, _ = np.histogram2d(u2[:, 0], u2[:, 1], bins=bins)
    e = he / he.sum() * P
    m = e > 5
    chi2 = float(((h1[m] - e[m]) ** 2 / (e[m] + e[m] / 4)).sum())
    return chi2, stats.chi2.sf(chi2, m.sum() - 1), int(m.sum())


MIRROR_Y = 3.0
CLIGHT = np.array([[-0.25, 1.0, 0.25], [0.25, 1.0, 0.25], [0.25, 1.0, -0.25], [-0.25, 1.0, -0.25]])  # faces +y


def mirror_scene(res, mirror=None):
    """the floor under a planar mirror (the quad `mirror`; default horizontal at MIRROR_Y, 4 x 4, facing down) and
    the small light CLIGHT facing the mirror"""
    if mirror is None:
        mirror = [[-2, MIRROR_Y, -2], [2, MIRROR_Y, -2], [2, MIRROR_Y, 2], [-2, MIRROR_Y, 2]]
    return pp.load_scene({
        "camera": {"origin": [0.0, 2.0, -4.0], "target": [0.0, 0.0, 0.5], "fov": 40, "resolution": [res, res]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]}, "k": {"type": "null"},
                      "mirror": {"type": "mirror", "reflectance": [0.9, 0.9, 0.9]}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "mirror", "vertices": mirror},
                   {"type": "quad", "material": "k", "emission": [LE] * 3, "vertices": CLIGHT.tolist()}],
        "integrator": {"max_segments": 3},
    })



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


def mirror_paths(sc, cam, u, y, x1, m, mirror_normal=(0, -1, 0)):
    """stored caustic paths camera -> floor point x1 -> mirror point m -> light point y (P, 4) of a mirror scene
    (mirror_scene: the mirror is prim 2, the light prim 4), raster points u"""
    v = np.zeros((len(u), 4), layout.PATH_VERTEX)
    set_camera_vertex(v, cam, u)
    set_vertex(v, 1, x1, (0, 1, 0), VTX_DIFFUSE, sc.material_index("floor"))
    set_vertex(v, 2, m, mirror_normal, VTX_SPECULAR, sc.material_index("mirror"), prim=2)
    set_vertex(v, 3, y, (0, 1, 0), VTX_EMITTER | VTX_DIFFUSE, sc.material_index("k"), prim=4, light=0)
    return v


def seed_only_iteration_images(d, iterations):
    """Per outer iteration of driver ``d``, the image its seeds alone estimate — every seed paid f R at its
    raster point (the flush) plus the pt classes, on the image's scale: the expectation of the chains'
    deposits (tests/test_regeneration.py's seed measure, tests/test_custom_pool.py). Returns (iterations,
    H, W, 3) float64."""
    d.estimate_mean_energy()
    out, prev = [], 0.0
    for _ in range(iterations):
        d.start_iteration()
        d.flush_unreached()
        cur = d.image().astype(np.float64) * d.iterations
        out.append(cur - prev)
        prev = cur
    return np.array(out)


def assert_chains_keep_the_target(u, final, u2, st, key, res, label):
    """The stationarity check of chains started at exact samples u of the target: every mutation was a
    ``key`` perturbation (stats key prefix: "lens_new", "caustic"), the chains really moved (acceptance in
    (0.2, 0.99), median displacement > 1 px), and their final pixel distribution matches an independent exact
    sample u2 (chi^2 p > 1e-3)."""
    assert st[f"{key}_tried"] == st["mutations_tried"]
    assert st["not_perturbable"] == 0
    acc = st[f"{key}_accepted"] / st[f"{key}_tried"]
    assert 0.2 < acc < 0.99, acc
    assert np.median(np.hypot(*(final - u).T)) > 1.0
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p > 1e-3, f"{label}: chi2 {chi2:.1f} over {cells} cells (p = {p:.2e})"
