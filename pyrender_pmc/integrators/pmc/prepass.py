"""The energy pre-pass: Ẽ, the mean luminance energy of the redistributed path classes per eye path.

``spp_estimate`` stratified positions per pixel traced by the seed kernel (SEED_MODE_ENERGY) with their own
random-number key, so e_d = Ẽ / M does not depend on the seeds it is used with (a separate pass: exact,
notes §1.3). Its deposits go to a scratch film (the pass is not part of the image); its eye paths are added
to the tracking image (sum and sum of squares per pixel), which the perceptual-variance pool reads.
"""
from __future__ import annotations

import numpy as np

from ...errors import PyrenderPMCError
from .pools.base import Prepass
from .pools.base import in_caustic_class
from .pools.stratified import stratified_positions

PREPASS_KEY = 0x5EED5EED


def estimate_mean_energy(population, spp_estimate: int, rng_seed: int, pt_mask: int) -> Prepass:
    """Trace the pre-pass on ``population`` (the render's random-number key ``rng_seed``, the pt classes of
    ``pt_mask`` split off as in the render) and return Ẽ, R_G2C and the pt classes' mean energy."""
    width, height = population.width, population.height
    n_pixels = width * height
    rng = np.random.default_rng([rng_seed, 0x5EED])
    pos = stratified_positions(rng, width, height, np.full(n_pixels, spp_estimate))
    ids = np.arange(pos.shape[0], dtype=np.uint64)
    f, W, pt, _, sig = population.trace_energies(pos, ids, np.ones(pos.shape[0], np.float32), 0, pt_mask,
                                                 into_image=False, key=(rng_seed ^ PREPASS_KEY) & 0xFFFFFFFF)
    E = float(W.mean())
    # R_G2C: the share of eye seeds whose kept path is in the light tracer's caustic class (fixed here,
    # before any seed it weights is drawn)
    R_G2C = float(np.mean(in_caustic_class(sig) & (W > 0)))
    pt_mean = float(pt[:, 3].mean())
    if not (E > 0):
        if pt[:, 3].mean() > 0:
            E = float("inf")  # nothing to redistribute: every seed gets 0 chains (all light is in pt classes)
        else:
            raise PyrenderPMCError("the energy pre-pass found no light reaching the camera (Ẽ = 0): does the "
                                   "scene have a light the camera can see, directly or through surfaces?")
    return Prepass(E_mean=E, R_G2C=R_G2C, pt_mean=pt_mean, n_pixels=n_pixels)
