"""The energy pre-pass: Ẽ, the mean luminance energy of the redistributed path classes per eye path.

``spp_estimate`` stratified positions per pixel traced by the seed kernel (SEED_MODE_ENERGY) with their own
random-number key, so e_d = Ẽ / M does not depend on the seeds it is used with (a separate pass: exact,
notes §1.3). Its deposits go to a scratch film (the pass is not part of the image); its eye paths are added
to the tracking image (sum and sum of squares per pixel), which the perceptual-variance pool reads.
"""
from __future__ import annotations

import numpy as np

from ...errors import PyrenderPMCError
from .pools.stratified import stratified_positions

PREPASS_KEY = 0x5EED5EED


def estimate_mean_energy(driver) -> float:
    st = driver.settings
    pop = driver.population
    rng = np.random.default_rng([driver.seed, 0x5EED])
    pos = stratified_positions(rng, driver.width, driver.height, np.full(driver.n_pixels, st.spp_estimate))
    ids = np.arange(pos.shape[0], dtype=np.uint64)
    f, W, split, _, sig = pop.trace_energies(pos, ids, np.ones(pos.shape[0], np.float32), 0, driver.split_mask,
                                        into_image=False, seed=(driver.seed ^ PREPASS_KEY) & 0xFFFFFFFF)
    E = float(W.mean())
    from .pools.caustics import in_caustic_class
    # R_G2C: the share of eye seeds whose kept path is in the light tracer's caustic class (fixed here,
    # before any seed it weights is drawn)
    driver.R_G2C = float(np.mean(in_caustic_class(sig) & (W > 0)))
    driver.stats["R_G2C"] = driver.R_G2C
    driver.stats["prepass_split_mean"] = float(split[:, 3].mean())
    if not (E > 0):
        if split[:, 3].mean() > 0:
            return float("inf")  # nothing to redistribute: every seed gets 0 chains (all light is split off)
        raise PyrenderPMCError("the energy pre-pass found no light reaching the camera (Ẽ = 0): does the "
                               "scene have a light the camera can see, directly or through surfaces?")
    return E
