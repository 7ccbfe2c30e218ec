"""Small float64 numpy reference implementations used only by the tests.

They are written independently of the OpenCL code where that is cheap (the conductor Fresnel term uses
complex arithmetic instead of the closed form of the kernel, the dielectric Fresnel term goes through
Snell's law explicitly). Directions are ``(..., 3)`` arrays; local frames have z along the normal.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

MASK32 = np.uint64(0xFFFFFFFF)


# ---- Philox4x32-10 (Salmon et al. 2011; constants of Random123) ---------------------------------

def philox4x32_10(ctr, key, rounds: int = 10):
    """Philox4x32-``rounds`` of ``ctr`` (..., 4) and ``key`` (..., 2) uint32 arrays."""
    c = [np.asarray(ctr, dtype=np.uint64)[..., i] for i in range(4)]
    k = [np.asarray(key, dtype=np.uint64)[..., i] for i in range(2)]
    M0, M1 = np.uint64(0xD2511F53), np.uint64(0xCD9E8D57)
    W0, W1 = np.uint64(0x9E3779B9), np.uint64(0xBB67AE85)
    for _ in range(rounds):
        p0 = M0 * c[0]  # < 2^64: exact in uint64
        p1 = M1 * c[2]
        hi0, lo0 = p0 >> np.uint64(32), p0 & MASK32
        hi1, lo1 = p1 >> np.uint64(32), p1 & MASK32
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0]
        k = [(k[0] + W0) & MASK32, (k[1] + W1) & MASK32]
    return np.stack(c, axis=-1).astype(np.uint32)


# ---- frames -----------------------------------------------------------------------------------

def normalize(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def make_basis(n):
    """Duff et al. 2017 orthonormal basis (t, b) around unit n (same as kernels/common/math.h)."""
    n = np.asarray(n, dtype=np.float64)
    s = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (s + n[2])
    bb = n[0] * n[1] * a
    t = np.array([1.0 + s * n[0] * n[0] * a, s * bb, -s * n[0]])
    b = np.array([bb, s + n[1] * n[1] * a, -n[1]])
    return t, b


def to_local(v, n):
    t, b = make_basis(n)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([v @ t, v @ b, v @ np.asarray(n, dtype=np.float64)], axis=-1)


def to_world(v, n):
    t, b = make_basis(n)
    v = np.asarray(v, dtype=np.float64)
    return v[..., 0:1] * t + v[..., 1:2] * b + v[..., 2:3] * np.asarray(n, dtype=np.float64)


def spherical_dir(theta, phi):
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def uniform_sphere(n, rng):
    z = rng.uniform(-1.0, 1.0, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def reflect(w, n):
    w, n = np.asarray(w, float), np.asarray(n, float)
    return 2.0 * np.sum(w * n, axis=-1, keepdims=True) * n - w


def refract(w, n, eta):
    """Refraction of w (on the side of n) into the other side, eta = n_t / n_i; None on TIR."""
    w, n = np.asarray(w, float), np.asarray(n, float)
    cos_i = float(np.dot(w, n))
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    if sin2_t >= 1.0:
        return None
    cos_t = np.sqrt(1.0 - sin2_t)
    return -w / eta + (cos_i / eta - cos_t) * n


# ---- sampling densities -----------------------------------------------------------------------

def pdf_cosine_hemisphere(w_local):
    return np.maximum(np.asarray(w_local)[..., 2], 0.0) / np.pi


# ---- GGX --------------------------------------------------------------------------------------

def ggx_D(m, alpha):
    m = np.asarray(m, float)
    cz = m[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cos2 = cz * cz
        tan2 = (1.0 - cos2) / cos2
        d = 1.0 / (np.pi * alpha ** 2 * cos2 * cos2 * (1.0 + tan2 / alpha ** 2) ** 2)
    return np.where(cz > 0, d, 0.0)


def ggx_lambda(w, alpha):
    w = np.asarray(w, float)
    cz = w[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tan2 = (1.0 - cz * cz) / (cz * cz)
        lam = 0.5 * (-1.0 + np.sqrt(1.0 + alpha ** 2 * tan2))
    return np.where(cz != 0, lam, np.inf)


def ggx_G1(w, alpha):
    return 1.0 / (1.0 + ggx_lambda(w, alpha))


def ggx_G2(wo, wi, alpha):
    """Height-correlated Smith masking-shadowing."""
    return 1.0 / (1.0 + ggx_lambda(wo, alpha) + ggx_lambda(wi, alpha))


def ggx_pdf_vndf(wo, m, alpha):
    wo, m = np.asarray(wo, float), np.asarray(m, float)
    wm = np.sum(wo * m, axis=-1)
    return np.where((wm > 0) & (wo[..., 2] > 0),
                    ggx_G1(wo, alpha) * np.maximum(wm, 0) * ggx_D(m, alpha) / wo[..., 2], 0.0)


# ---- Fresnel ----------------------------------------------------------------------------------

def fresnel_dielectric(cos_i, eta):
    """Unpolarised Fresnel reflectance; eta = n_t / n_i, cos_i < 0 means the other side."""
    cos_i = np.asarray(cos_i, float)
    eta = np.where(cos_i < 0, 1.0 / eta, eta)
    ci = np.abs(cos_i)
    sin_t = np.sqrt(np.maximum(0.0, 1 - ci * ci)) / eta  # Snell: n_i sin_i = n_t sin_t
    tir = sin_t >= 1.0
    ct = np.sqrt(np.maximum(0.0, 1 - sin_t * sin_t))
    # amplitude coefficients with n_i = 1, n_t = eta
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = (ci - eta * ct) / (ci + eta * ct)
        rp = (eta * ci - ct) / (eta * ci + ct)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


def fresnel_conductor(cos_i, eta, k):
    """Unpolarised Fresnel reflectance of the complex IOR eta + i k (complex arithmetic)."""
    ci = np.abs(np.asarray(cos_i, float))[..., None]
    n = np.asarray(eta, float) + 1j * np.asarray(k, float)
    sin2 = 1.0 - ci * ci
    ct = np.sqrt(1.0 - sin2 / (n * n))
    rs = (ci - n * ct) / (ci + n * ct)
    rp = (n * ci - ct) / (n * ci + ct)
    return 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)


# ---- materials (local frame, ns = ng = z) -----------------------------------------------------

def conductor_f(wo, wi, alpha, eta, k):
    """Rough GGX conductor BRDF D G2 F / (4 cos_o cos_i) (rgb), 0 unless both above the surface."""
    wo, wi = np.broadcast_arrays(np.asarray(wo, float), np.asarray(wi, float))
    h = normalize(wo + wi)
    f = (ggx_D(h, alpha) * ggx_G2(wo, wi, alpha) / (4 * wo[..., 2] * wi[..., 2]))[..., None] \
        * fresnel_conductor(np.sum(wo * h, axis=-1), eta, k)
    ok = (wo[..., 2] > 0) & (wi[..., 2] > 0)
    return np.where(ok[..., None], f, 0.0)


def conductor_pdf(wo, wi, alpha):
    wo, wi = np.broadcast_arrays(np.asarray(wo, float), np.asarray(wi, float))
    h = normalize(wo + wi)
    wh = np.sum(wo * h, axis=-1)
    ok = (wo[..., 2] > 0) & (wi[..., 2] > 0) & (wh > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = ggx_pdf_vndf(wo, h, alpha) / (4 * wh)
    return np.where(ok, p, 0.0)


@lru_cache(maxsize=None)
def gauss_legendre(n: int):
    """Gauss-Legendre nodes and weights on [-1, 1] (scipy's fast roots for large n)."""
    try:
        from scipy.special import roots_legendre
        x, w = roots_legendre(n)
    except ImportError:  # pragma: no cover
        x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def conductor_albedo(wo, alpha, eta=(0.0, 0.0, 0.0), k=(1.0, 1.0, 1.0), n=2000):
    """Directional albedo  E(wo) = integral of f cos_i over wi  of the GGX conductor, by Gauss-Legendre
    quadrature over the microfacet normal in the coordinates (xi, phi), xi the CDF of D(m) cos(theta_m)
    (tan^2 theta_m = alpha^2 xi / (1 - xi)), where  f cos_i dwi = G2 F max(0, wo.m) / (wo.z m.z) dxi dphi/2pi.
    Returns (rgb value, error estimate from halving n)."""
    wo = np.asarray(wo, float)

    def quad(nn):
        x, w = gauss_legendre(nn)
        xi = 0.5 * (x + 1)
        wxi = 0.5 * w
        xp, wp = gauss_legendre(2 * nn)
        phi = np.pi * (xp + 1)
        wphi = np.pi * wp
        tan2 = alpha ** 2 * xi / (1 - xi)
        cos_m = 1 / np.sqrt(1 + tan2)
        sin_m = np.sqrt(np.maximum(0, 1 - cos_m ** 2))
        m = np.stack([np.outer(sin_m, np.cos(phi)), np.outer(sin_m, np.sin(phi)),
                      np.outer(cos_m, np.ones_like(phi))], axis=-1)
        wm = m @ wo
        wi = 2 * wm[..., None] * m - wo
        valid = (wm > 0) & (wi[..., 2] > 0)
        g = np.where(valid, ggx_G2(np.broadcast_to(wo, wi.shape), wi, alpha), 0.0)
        integrand = (g * np.maximum(wm, 0) / (wo[2] * m[..., 2]))[..., None] * fresnel_conductor(wm, eta, k)
        ww = np.outer(wxi, wphi) / (2 * np.pi)
        return np.einsum("ij,ijc->c", ww, integrand)

    a = quad(n)
    b = quad(n // 2)
    return a, np.abs(a - b)
