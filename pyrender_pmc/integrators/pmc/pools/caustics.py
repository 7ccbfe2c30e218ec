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
from .. import constants
from .base import Pool, SeedBatch, in_caustic_class

# path classes that hold caustic-class paths: in pt_classes, an eye seed's path of 𝒞 would be path traced
# (splatted with R_pixel) before the caustic weight w_E could apply
CLASSES_SHARED_WITH_LIGHT_SEEDS = ("diffuse", "caustic")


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


class CausticWeighting:
    """How 𝒞 is shared between the eye seeds and the light seeds (settings.caustic_weights): the constants
    w_E, w_L and the light seeds' energy factor, fixed after the pre-pass (:meth:`fix`) before any seed, or
    the paths' own balance weights from the seed kernels (``per_path``)."""

    # test hook (tests/test_regeneration.py): added to the light seeds' weight w_L, so that
    # w_E + w_L = 1 + PLANTED_WEIGHT_ERROR on the caustic class. Always 0 outside tests.
    PLANTED_WEIGHT_ERROR = 0.0

    def __init__(self, mode: str, n_uniform: int, n_L: int):
        caustic_weights(mode, 1.0, 1, 1, 1)   # "not implemented" before any work
        self.mode = mode
        self.n_uniform, self.n_L = int(n_uniform), int(n_L)
        self.per_path = mode == "balance"
        self.w_E, self.w_L = 1.0, 0.0   # until fixed by the pre-pass
        self.light_scale = 1.0           # factor on the light seeds' energies ("paper" weights)
        self.n_E = None                  # eye positions per pixel per iteration (per-path weights)

    def fix(self, R_G2C: float, n_pixels: int) -> dict:
        """Fix the constants from the pre-pass's R_G2C; returns their entries of result.stats."""
        self.w_E, self.w_L, n_expect, self.light_scale = caustic_weights(self.mode, R_G2C, n_pixels,
                                                                         self.n_uniform, self.n_L)
        self.w_L += self.PLANTED_WEIGHT_ERROR
        per_path = self.per_path   # the weights are the paths' own (NaN constants): report None
        return {"caustic_w_E": None if per_path else self.w_E, "caustic_w_L": None if per_path else self.w_L,
                "N_expect": n_expect, "caustic_N_E": self.n_E if per_path else None,
                "caustic_light_scale": self.light_scale}

    def eye_seed_weights(self, eye) -> np.ndarray:
        """The factor of an eye seed's R: w_E in 𝒞, else 1 (w_E: the constant, or with per-path weights the
        path's own w_E(x) from the kernel)."""
        return np.where(in_caustic_class(eye.signature), np.asarray(eye.balance_weight) if self.per_path
                        else self.w_E, 1.0)

    def light_seed_weights(self, balance_weight) -> np.ndarray:
        """R of the kept light seeds: w_L(x) of each path (per-path weights, + the test hook's planted
        error), else the constant w_L."""
        if self.per_path:
            return balance_weight + self.PLANTED_WEIGHT_ERROR
        return np.full(len(balance_weight), self.w_L)


class CausticsPool(Pool):
    name = "caustics"
    pool_id = constants.POOL_CAUSTICS

    def __init__(self, n_uniform: int, n_caustics: int, weights: str = "constant"):
        self.n_uniform = int(n_uniform)
        self.n_L = int(n_caustics)
        self.weighting = CausticWeighting(weights, self.n_uniform, self.n_L)
        self.traced = 0
        self.candidates = 0
        self.kept = 0

    def attach(self, setup):
        if set(setup.pt_classes) & set(CLASSES_SHARED_WITH_LIGHT_SEEDS):
            raise PyrenderPMCError("the caustics pool shares the caustic class with the eye seeds' redistributed "
                                   "paths: pt_classes must not contain 'diffuse' or 'caustic'")
        if self.weighting.per_path:
            # N_E = eye positions per pixel per iteration (a setting: N_uniform + N_variance / N_pixels)
            self.weighting.n_E = float(sum(p.eye_positions_per_pixel(setup.n_pixels) for p in setup.pools
                                           if p is not self))
            setup.tracer.enable_balance(self.weighting.n_E, float(self.n_L))

    def after_prepass(self, prepass):
        return self.weighting.fix(prepass.R_G2C, prepass.n_pixels)

    def eye_seed_weights(self, eye):
        return self.weighting.eye_seed_weights(eye)

    def draw(self, ctx):
        ids = ctx.new_path_ids(self.n_L)
        scale = self.n_uniform / self.n_L * self.weighting.light_scale
        light = ctx.tracer.trace_light(ids, scale)
        f, W, pos = light.f, light.W, light.positions
        self.traced += self.n_L
        self.candidates += int(light.candidates.sum())
        keep = np.nonzero(W > 0)[0]   # the others carry no energy: dropping them changes nothing
        self.kept += int(keep.size)
        ids, f, W, pos = ids[keep], f[keep], W[keep], pos[keep]
        R = self.weighting.light_seed_weights(light.balance_weight[keep])
        tracer = ctx.tracer

        def recorder(idx, slots, R_dep, ids=ids, scale=scale):
            tracer.record_light(ids[idx], R_dep, slots, scale)

        return SeedBatch(pool_id=self.pool_id, positions=pos.astype(np.float32), f=f, W=W, R=R,
                         path_class=np.full(keep.size, constants.PATH_CLASS_CAUSTIC), recorder=recorder,
                         info={"pool": self.name})

    def stats(self):
        return {"light_paths": self.traced, "candidates": self.candidates, "seeds_kept": self.kept,
                "yield": self.kept / self.traced if self.traced else 0.0}
