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
import pytest
from scipy import stats

from pyrender_pmc.integrators.pmc import PMCSettings
from pyrender_pmc.scene.device import DeviceScene, camera_record

from pmc_probes import cbox_ds  # noqa: F401 (a fixture: pytest finds it in this module)

from pmc_probes import (CLIGHT, MAXV, ReverseProbe, caustic_exact_samples, exact_samples, final_chi2, find_path,
                        floor_start, mirror_paths, mirror_scene, path_buf, pmc_probe, run_chains, run_proposals,
                        seed_paths)


@pytest.fixture(scope="module")
def cbox_seeds(cbox_ds):
    return seed_paths(cbox_ds)


RADII = np.array([5.0, 10.0, 50.0], np.float32)
ALPHA = np.array([0.5, 0.3, 0.2])


@pytest.mark.parametrize("signature", ["DL", "SSDL"])
@pytest.mark.statistical
def test_lens_proposals_match_reported_density(ctx, cbox_ds, cbox_seeds, signature):
    path, px, py = find_path(*cbox_seeds, signature)
    n = 1_000_000
    # in chunks, so the scratch for the retraced prefixes stays small
    out = run_proposals(ctx, cbox_ds, "probe_lens_proposals", path, px, py, RADII, ALPHA, n, chunk=1 << 17,
                        seed=1000)[:, 0]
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
    probe = ReverseProbe(ctx, cbox_ds, path, rows=1)
    rng = np.random.default_rng(5)
    done = 0
    scale = 559.2  # the box's size
    for _ in range(200):
        d = rng.uniform(-1.5, 1.5, 2).astype(np.float32)
        o = probe.move("probe_lens_reverse", px, py, d[0], d[1])[0]
        assert o[3] == signature.index("D") + 1  # l, the first non-specular vertex
        if o[0] == 0:
            continue  # the forward move itself was impossible (blocked or vertex type changed)
        assert o[0] == 1, "the reverse of a possible move must be possible"
        assert o[1] < 1e-4 * scale, f"reverse move ends {o[1]:.2e} away from the original path"
        assert abs(o[2]) < 1e-3
        done += 1
    assert done > 50


# ---- (c) invariance of the target in an analytic scene -------------------------------------------------

def run_invariance_chains(ctx, defines=None):
    """final pixel positions of 100k chains started at exact samples, after 100 lens mutations each"""
    res, P = 32, 100_000
    ds, cam, rng, u, v = floor_start(ctx, P, seed=17, res=res)
    final, p = run_chains(ctx, ds, v, u, PMCSettings(population=P, mutations=25, radii=(2.0, 6.0),
                                                    adapt_alpha="off"), seed=9, defines=defines)
    acc = p.stats["mutations_accepted"] / p.stats["mutations_tried"]
    u2, _, _ = exact_samples(cam, 4 * P, rng, res)
    return u, final, u2, acc, res


@pytest.mark.statistical
def test_lens_chains_keep_the_target_distribution(ctx):
    u, final, u2, acc, res = run_invariance_chains(ctx)
    assert 0.2 < acc < 0.99  # the chains really moved
    assert np.median(np.hypot(*(final - u).T)) > 1.0
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p > 1e-3, f"after 100 mutations: chi2 {chi2:.1f} over {cells} cells (p = {p:.2e})"


@pytest.mark.statistical
def test_invariance_check_detects_a_wrong_target(ctx):
    """The same check on a kernel whose target drops the connection edge's geometry term fails."""
    u, final, u2, acc, res = run_invariance_chains(ctx, defines={"PMC_TEST_DROP_EDGE_GEOMETRY": 1})
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p < 1e-6, f"a wrong target was not detected: chi2 {chi2:.1f} over {cells} cells"


# ---- the caustics perturbation: (c) in an analytic scene with a planar mirror ---------------------------

def test_mirror_scene_windings():
    n = np.cross(CLIGHT[1] - CLIGHT[0], CLIGHT[2] - CLIGHT[0])
    assert n[1] > 0 and n[0] == 0 and n[2] == 0


def run_caustic_chains(ctx, defines=None, P=100_000):
    res = 32
    sc = mirror_scene(res)
    ds = DeviceScene(sc, ctx)
    cam = camera_record(sc)[0]
    rng = np.random.default_rng(23)
    u, y, x1, m = caustic_exact_samples(cam, P, rng, res)
    v = mirror_paths(sc, cam, u, y, x1, m)  # the mirror's winding faces -y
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
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p > 1e-3, f"after 100 caustic mutations: chi2 {chi2:.1f} over {cells} cells (p = {p:.2e})"


@pytest.mark.statistical
def test_caustic_invariance_check_detects_a_wrong_jacobian(ctx):
    u, final, u2, acc, res, st = run_caustic_chains(ctx, defines={"PMC_TEST_DROP_CAUSTIC_JACOBIAN": 1})
    chi2, p, cells = final_chi2(u, final, u2, res)
    assert p < 1e-6, f"a wrong Jacobian was not detected: chi2 {chi2:.1f} over {cells} cells"


# ---- the caustics perturbation: (a) proposals vs the reported density, (b) reverse moves --------------

@pytest.mark.statistical
def test_caustic_proposals_match_reported_density(ctx, cbox_ds, cbox_seeds):
    """Angles of 10^6 proposals from a fixed E D S S L path (floor <- sphere <- light) against the
    density the code reports (caustic_density: the mixture over the path's scaled angle ranges)."""
    path, px, py = find_path(*cbox_seeds, "DSSL")
    n = 1_000_000
    out = run_proposals(ctx, cbox_ds, "probe_caustic_proposals", path, px, py, RADII, ALPHA, n, chunk=1 << 16,
                        seed=77)[:, 0]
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
    probe = ReverseProbe(ctx, cbox_ds, path, rows=3)
    rng = np.random.default_rng(8)
    done = 0
    for _ in range(200):
        th, ph = rng.uniform(1e-4, 5e-3), rng.uniform(0, 2 * np.pi)
        o = probe.run("probe_caustic", np.int32(len(path)), np.float32(th), np.float32(ph))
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
    probe = pmc_probe(ctx)
    return probe.run("probe_connect_bounce", 1, (MAXV + 2, 4), np.float32, *ds.args(), path_buf(probe, path),
                     np.int32(len(path)))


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
