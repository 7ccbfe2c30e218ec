"""Pearson chi^2 goodness-of-fit tests of sampling routines, in the style of Mitsuba's ``chi2.py`` and
pbrt's ``ChiSquareTest``.

Samples are histogrammed on a grid (on the sphere: ``n_theta`` cells uniform in cos(theta) times
``n_phi`` cells in phi, so each cell has the same solid angle); the expected count of a cell is
``n_samples`` times the integral of the pdf over the cell, computed by tensor Gauss-Legendre quadrature
in (cos(theta), phi) (dw = dcos(theta) dphi). A sub-probability density (a sampler that may fail) is
handled by one extra "failed" cell with expected count ``n_samples (1 - integral of the pdf)``. Cells
with expected count < 5 are pooled (smallest first, into groups of at least 5) and the p-value is the
upper tail of the chi^2 distribution (scipy). The test fails early on a negative pdf, a pdf integral
> 1 + tol, or samples in a cell where the pdf is identically 0. On failure both histograms are
printed (coarsened, as text) and written as ``.npz`` to ``$PYRENDER_PMC_CHI2_DUMP`` (default: the
system temp directory).

Use :func:`sidak_alpha` for the per-test significance level when a test file runs several tests.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

SIGNIFICANCE = 0.01
POOL_THRESHOLD = 5.0


def sidak_alpha(alpha: float, n_tests: int) -> float:
    """Per-test level so that n_tests independent tests have family-wise error rate alpha."""
    return 1.0 - (1.0 - alpha) ** (1.0 / max(1, n_tests))


@dataclass
class Chi2Result:
    name: str
    passed: bool
    p_value: float
    statistic: float
    dof: int
    alpha: float
    message: str
    observed: np.ndarray = field(repr=False)
    expected: np.ndarray = field(repr=False)
    dump_path: str | None = None

    def __bool__(self):
        return self.passed


@lru_cache(maxsize=None)
def _leggauss(order: int):
    return np.polynomial.legendre.leggauss(order)


# ---- grids ------------------------------------------------------------------------------------

class SphereGrid:
    """n_theta cells uniform in z = cos(theta) in [-1, 1] times n_phi cells in phi in [0, 2 pi)."""

    def __init__(self, n_theta: int = 40, n_phi: int = 80, z_range=(-1.0, 1.0)):
        self.n_theta, self.n_phi = n_theta, n_phi
        self.z0, self.z1 = z_range
        self.shape = (n_theta, n_phi)

    def bin(self, dirs) -> np.ndarray:
        d = np.asarray(dirs, dtype=np.float64)
        z = np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1.0, 1.0)
        phi = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * np.pi)
        iz = np.floor((z - self.z0) / (self.z1 - self.z0) * self.n_theta).astype(np.int64)
        ip = np.floor(phi / (2 * np.pi) * self.n_phi).astype(np.int64)
        inside = (iz >= -1) & (iz <= self.n_theta)
        if not np.all(inside):
            raise ValueError("samples outside the grid's z range")
        iz = np.clip(iz, 0, self.n_theta - 1)
        ip = np.clip(ip, 0, self.n_phi - 1)
        return np.bincount(iz * self.n_phi + ip, minlength=self.n_theta * self.n_phi).reshape(self.shape)

    def nodes(self, order: int, cells=None):
        """Quadrature nodes of the given flat cell indices (default all): (dirs (M, 3), weights (M,),
        cell index (M,)); the weights include dw = dz dphi."""
        x, w = _leggauss(order)
        cells = np.arange(self.n_theta * self.n_phi) if cells is None else np.asarray(cells)
        dz = (self.z1 - self.z0) / self.n_theta
        dp = 2 * np.pi / self.n_phi
        it, ip = cells // self.n_phi, cells % self.n_phi
        t = 0.5 * (x + 1)
        Z = self.z0 + dz * (it[:, None, None] + t[None, :, None])
        P = dp * (ip[:, None, None] + t[None, None, :])
        Z, P = np.broadcast_arrays(Z, P)
        W = np.broadcast_to((0.25 * dz * dp) * np.outer(w, w), Z.shape)
        r = np.sqrt(np.maximum(0.0, 1.0 - Z * Z))
        dirs = np.stack([r * np.cos(P), r * np.sin(P), Z], axis=-1).reshape(-1, 3)
        cell = np.broadcast_to(cells[:, None, None], Z.shape).reshape(-1)
        return dirs, W.reshape(-1), cell


class SquareGrid:
    """n x n cells on [0, 1]^2 (e.g. barycentric coordinates of triangle samples)."""

    def __init__(self, n: int = 50):
        self.n = n
        self.shape = (n, n)

    def bin(self, pts) -> np.ndarray:
        p = np.asarray(pts, dtype=np.float64)
        if np.any(p < 0) or np.any(p > 1):
            raise ValueError("samples outside [0, 1]^2")
        ij = np.clip(np.floor(p * self.n).astype(np.int64), 0, self.n - 1)
        return np.bincount(ij[:, 0] * self.n + ij[:, 1], minlength=self.n * self.n).reshape(self.shape)

    def nodes(self, order: int, cells=None):
        x, w = _leggauss(order)
        cells = np.arange(self.n * self.n) if cells is None else np.asarray(cells)
        h = 1.0 / self.n
        t = 0.5 * (x + 1)
        X = h * (cells[:, None, None] // self.n + t[None, :, None])
        Y = h * (cells[:, None, None] % self.n + t[None, None, :])
        X, Y = np.broadcast_arrays(X, Y)
        W = np.broadcast_to((0.25 * h * h) * np.outer(w, w), X.shape)
        cell = np.broadcast_to(cells[:, None, None], X.shape).reshape(-1)
        return np.stack([X, Y], axis=-1).reshape(-1, 2), W.reshape(-1), cell


def _integrate(grid, pdf, order, cells):
    pts, w, cell = grid.nodes(order, cells)
    vals = np.asarray(pdf(pts), dtype=np.float64).reshape(-1)
    if np.any(~np.isfinite(vals)):
        raise AssertionError("pdf returned non-finite values")
    if np.any(vals < 0):
        raise AssertionError(f"pdf is negative at {np.count_nonzero(vals < 0)} quadrature nodes "
                             f"(min {vals.min():.3g})")
    size = int(np.prod(grid.shape))
    integ = np.bincount(cell, weights=vals * w, minlength=size)[cells]
    nonzero = np.bincount(cell, weights=(vals > 0).astype(np.float64), minlength=size)[cells] > 0
    return integ, nonzero


def cell_integrals(grid, pdf, order: int = 6, tol: float = 2e-8, max_order: int = 96) -> np.ndarray:
    """Integral of ``pdf(points) -> (M,)`` over every cell of the grid by per-cell Gauss-Legendre
    quadrature, refined (order doubled) in the cells where two successive orders differ by more
    than ``tol`` (absolute probability; 2e-8 is 0.02 counts at 1e6 samples). Cells where the pdf is 0
    at every node are exact zeros."""
    size = int(np.prod(grid.shape))
    cells = np.arange(size)
    prev, nonzero = _integrate(grid, pdf, order, cells)
    result = prev.copy()
    active = cells
    while active.size and order < max_order:
        order *= 2
        cur, nz = _integrate(grid, pdf, order, active)
        nonzero[active] |= nz
        result[active] = cur
        bad = np.abs(cur - prev) > tol
        active, prev = active[bad], cur[bad]
    result[~nonzero] = 0.0
    return result.reshape(grid.shape)


# ---- the test ---------------------------------------------------------------------------------

def _pool(obs, exp, threshold):
    order = np.argsort(exp, kind="stable")
    obs, exp = obs[order], exp[order]
    big = exp >= threshold
    o_out, e_out = list(obs[big]), list(exp[big])
    po = pe = 0.0
    for o, e in zip(obs[~big], exp[~big]):
        po += o
        pe += e
        if pe >= threshold:
            o_out.append(po)
            e_out.append(pe)
            po = pe = 0.0
    if pe > 0 or po > 0:
        if e_out:  # remainder joins the smallest bin
            j = int(np.argmin(e_out))
            o_out[j] += po
            e_out[j] += pe
        else:
            o_out.append(po)
            e_out.append(pe)
    return np.asarray(o_out, float), np.asarray(e_out, float)


def _ascii(a, rows=20, cols=40):
    a = np.asarray(a, float)
    r = max(1, a.shape[0] // rows)
    c = max(1, a.shape[1] // cols)
    h = a[: a.shape[0] // r * r, : a.shape[1] // c * c]
    h = h.reshape(h.shape[0] // r, r, h.shape[1] // c, c).sum(axis=(1, 3))
    ramp = " .:-=+*#%@"
    mx = h.max() if h.max() > 0 else 1.0
    return "\n".join("|" + "".join(ramp[min(9, int(9.999 * v / mx))] for v in row) + "|" for row in h)


def _dump(name, observed, expected):
    d = os.environ.get("PYRENDER_PMC_CHI2_DUMP") or tempfile.gettempdir()
    os.makedirs(d, exist_ok=True)
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    path = os.path.join(d, f"chi2_{safe}.npz")
    np.savez(path, observed=observed, expected=expected)
    return path


def chi2_test(observed, expected_prob, n_samples: int, name: str = "chi2", alpha: float = SIGNIFICANCE,
              integral_tol: float = 1e-3, threshold: float = POOL_THRESHOLD) -> Chi2Result:
    """chi^2 test of a histogram ``observed`` (counts of successful samples) against the cell
    probabilities ``expected_prob`` (same shape), out of ``n_samples`` attempts."""
    from scipy.stats import chi2 as chi2_dist

    observed = np.asarray(observed, dtype=np.float64)
    expected_prob = np.asarray(expected_prob, dtype=np.float64)
    expected = expected_prob * n_samples

    def fail(msg, stat=np.nan, dof=0, p=0.0):
        path = _dump(name, observed, expected)
        full = (f"{name}: {msg}\n  observed (coarsened):\n{_ascii(observed)}\n  expected (coarsened):\n"
                f"{_ascii(expected)}\n  histograms written to {path}")
        print(full)
        return Chi2Result(name, False, p, stat, dof, alpha, full, observed, expected, path)

    if np.any(expected_prob < 0):
        return fail("negative expected cell probability")
    total = expected_prob.sum()
    if total > 1.0 + integral_tol:
        return fail(f"pdf integrates to {total:.6f} > 1 + {integral_tol}")
    bad = (expected == 0) & (observed > 0)
    if np.any(bad):
        return fail(f"{int(observed[bad].sum())} samples in {np.count_nonzero(bad)} cells of zero pdf")
    n_ok = observed.sum()
    if n_ok > n_samples:
        return fail("more samples in the histogram than attempts")
    obs = list(observed[expected > 0])
    exp = list(expected[expected > 0])
    # the 'failed sample' cell of a sub-probability density
    obs.append(n_samples - n_ok)
    exp.append(max(0.0, n_samples * (1.0 - total)))
    o, e = _pool(np.asarray(obs), np.asarray(exp), threshold)
    keep = e > 0
    stat = float(np.sum((o[keep] - e[keep]) ** 2 / e[keep]))
    dof = int(np.count_nonzero(keep)) - 1
    if dof < 1:
        return fail("not enough cells for a chi^2 test")
    p = float(chi2_dist.sf(stat, dof))
    if not p >= alpha:
        return fail(f"rejected: chi^2 = {stat:.1f}, dof = {dof}, p = {p:.3g} < alpha = {alpha:.3g}",
                    stat, dof, p)
    msg = f"{name}: chi^2 = {stat:.1f}, dof = {dof}, p = {p:.3g} (alpha = {alpha:.3g})"
    return Chi2Result(name, True, p, stat, dof, alpha, msg, observed, expected)


def chi2_sphere(dirs, n_samples: int, pdf, name: str = "chi2", alpha: float = SIGNIFICANCE,
                n_theta: int = 40, n_phi: int = 80, order: int = 6, integral_tol: float = 1e-3) -> Chi2Result:
    """chi^2 test of successful direction samples ``dirs`` (K, 3), out of ``n_samples`` attempts,
    against the solid-angle density ``pdf(dirs (M, 3)) -> (M,)``."""
    grid = SphereGrid(n_theta, n_phi)
    obs = grid.bin(dirs)
    try:
        exp = cell_integrals(grid, pdf, order)
    except AssertionError as e:
        return Chi2Result(name, False, 0.0, np.nan, 0, alpha, f"{name}: {e}", obs, np.zeros_like(obs, float))
    return chi2_test(obs, exp, n_samples, name, alpha, integral_tol)


def chi2_square(pts, n_samples: int, pdf=None, cell_prob=None, name: str = "chi2",
                alpha: float = SIGNIFICANCE, n: int = 50, order: int = 6) -> Chi2Result:
    """chi^2 test of 2D samples in [0, 1]^2 against ``pdf(points (M, 2))`` or exact ``cell_prob(grid)``."""
    grid = SquareGrid(n)
    obs = grid.bin(pts)
    exp = cell_prob(grid) if cell_prob is not None else cell_integrals(grid, pdf, order)
    return chi2_test(obs, exp, n_samples, name, alpha)
