"""The caustics pool (the paper's §3.2 "caustics paths traced from the lights") and the weights that
share the caustic class 𝒞 between it and the eye seeds without bias (docs/regeneration.md).

Per outer iteration a fixed number N_L = n_caustics of light subpaths is traced (kernels/pmc/light_seed.cl:
a light by power and a point on it, a cosine-weighted direction, BSDF sampling with Russian roulette);
every non-specular vertex is connected to the camera and the connections that form caustics paths (at
least CAUSTIC_MIN_VERTICES = 4 vertices, see kernels/pmc/constants.h, >= 1 specular vertex, x1 non-specular) are the candidates; one per light path is kept by
reservoir choice, its energy divided by its selection probability and scaled so that the N_L light seeds
together estimate N_uniform times the image of 𝒞. N_L counts light paths traced, not caustics found.

𝒞 is exactly the set of paths that light tracer produces: the same criterion and the same maximum
length (MAX_PATH_VERTICES), no emitter inside the path. Eye seeds decide membership after their energy
trace from their path signature (in_caustic_class).

Weights (settings.caustic_weights), constants fixed before sampling:
  "constant": w_E = N_expect / (N_expect + N_L) for eye seeds in 𝒞, w_L = 1 − w_E for light seeds,
              N_expect = R_G2C · N_pixels · N_uniform with R_G2C the share of the pre-pass's eye seeds in 𝒞.
              R_G2C = 0 (no eye seed found 𝒞 in the pre-pass) gives w_E = 0, w_L = 1: the light seeds
              alone estimate 𝒞 (unbiased; eye seeds in 𝒞 then carry R = 0).
  "paper":    the paper's literal R_caustics = N_expect/(N_L + N_expect) for both, with each light seed's
              energy scaled by N_L/N_expect (the mean energy of one eye-found caustic seed), which makes
              it unbiased; needs R_G2C > 0 (else a clear error).
  "balance":  per path, the balance heuristic over the two techniques' densities of the path
              (kernels/pmc/technique_pdf.h): w_E(x) = N_E p_E / (N_E p_E + N_L p_L), w_L(x) = 1 − w_E(x),
              N_E eye positions per pixel and N_L light paths per iteration; computed in the seed kernels
              from the stored path (eye seeds in 𝒞: R = R_pixel w_E(x); light seeds: R = w_L(x)).
"""
from __future__ import annotations

import math

import numpy as np

from ....errors import PyrenderPMCError
from .. import constants as K
from .base import Pool, SeedBatch


def in_caustic_class(sig) -> np.ndarray:
    """Membership in 𝒞 from the seed kernel's path signatures: the fields and the test of
    sig_in_caustic_class / in_caustic_class in kernels/pmc/path_class.h, with the layout's masks and
    shifts (PATH_SIG_*) and CAUSTIC_MIN_VERTICES read from kernels/pmc/constants.h."""
    sig = np.asarray(sig, np.int64)
    n = sig & K.PATH_SIG_N_MASK
    v1_spec = (sig & K.PATH_SIG_V1_SPEC) != 0
    n_spec = (sig >> K.PATH_SIG_NSPEC_SHIFT) & K.PATH_SIG_NSPEC_MASK
    interior_emitter = (sig & K.PATH_SIG_INTERIOR_EMITTER) != 0
    return (n >= K.CAUSTIC_MIN_VERTICES) & ~v1_spec & (n_spec >= 1) & ~interior_emitter


def caustic_weights(mode: str, R_G2C: float, n_pixels: int, n_uniform: int, n_L: int):
    """(w_E, w_L, N_expect, light_scale): the weight of eye seeds in 𝒞, the weight of light seeds, and
    the factor on the light seeds' energy (1: the N_L light seeds estimate N_uniform x the 𝒞 image)."""
    n_expect = float(R_G2C) * n_pixels * n_uniform
    if mode == "constant":
        w_E = n_expect / (n_expect + n_L) if n_expect + n_L > 0 else 0.0
        return w_E, 1.0 - w_E, n_expect, 1.0
    if mode == "paper":
        # the paper's single R_caustics = N_expect / (N_add + N_expect) on both; unbiased only when each
        # light seed carries the mean energy of one eye-found caustic seed, i.e. our light energies
        # x N_L / N_expect (then w_L f = R_c f N_L / N_expect: the same product as "constant")
        if not n_expect > 0:
            raise PyrenderPMCError("caustic_weights='paper' needs R_G2C > 0 (the pre-pass found no eye seed "
                                   "in the caustic class); use caustic_weights='constant'")
        R_c = n_expect / (n_L + n_expect)
        return R_c, R_c, n_expect, n_L / n_expect
    if mode == "balance":
        # per path, in the seed kernels: no constants (NaN marks them as per-path)
        return math.nan, math.nan, n_expect, 1.0
    raise PyrenderPMCError(f"caustic_weights={mode!r} is not implemented (available: 'constant', 'balance', "
                           "'paper')")


class CausticsPool(Pool):
    name = "caustics"
    pool_id = K.POOL_CAUSTICS

    def __init__(self, n_uniform: int, n_caustics: int):
        self.n_uniform = int(n_uniform)
        self.n_L = int(n_caustics)
        self.traced = 0
        self.candidates = 0
        self.kept = 0

    def draw(self, s, driver):
        pop = driver.population
        ids = driver.new_path_ids(self.n_L)
        scale = self.n_uniform / self.n_L * driver.light_scale
        f, W, pos, cand = pop.trace_light(K.SEED_MODE_ENERGY, ids, np.zeros(self.n_L), None, scale)
        self.traced += self.n_L
        self.candidates += int(cand.sum())
        keep = np.nonzero(W > 0)[0]   # the others carry no energy: dropping them changes nothing
        self.kept += int(keep.size)
        ids, f, W, pos = ids[keep], f[keep], W[keep], pos[keep]
        if driver.balance:   # w_L(x) of each kept path, from the kernel (+ the test hook's planted error)
            R = pop.last_weights[keep] + driver.PLANTED_WEIGHT_ERROR
        else:
            R = np.full(keep.size, driver.w_L)

        def recorder(idx, slots, R_dep, ids=ids, scale=scale):
            pop.trace_light(K.SEED_MODE_RECORD, ids[idx], R_dep, slots, scale)

        return SeedBatch(pool_id=self.pool_id, positions=pos.astype(np.float32), f=f, W=W, R=R,
                         path_class=np.full(keep.size, K.PATH_CLASS_CAUSTIC), recorder=recorder,
                         info={"pool": self.name})

    def stats(self):
        return {"light_paths": self.traced, "candidates": self.candidates, "seeds_kept": self.kept}
