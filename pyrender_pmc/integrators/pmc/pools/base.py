"""The regeneration-pool interface.

At the start of outer iteration s the driver asks every pool for its seeds of that iteration
(:meth:`Pool.draw`). A pool decides everything that weights its seeds — how many, where, their weight R —
before any of them is traced, from iterations before s only; then it traces their energies and returns a
:class:`SeedBatch`. The driver then fixes the chain count of every seed and the order in which seeds start
(a permutation drawn before the values are known) — the seeds' values never decide which seed is run and
which is paid its energy (docs/pmc.md, "An exact end of render").

Normalisation: every pool is scaled so that its seeds of one iteration estimate ``n_uniform`` times its
share of the image (the pixel pool: sum of R over a pixel's positions = n_uniform; the caustics pool: its
light seeds together estimate n_uniform times the caustic image). The image is the deposits divided by
``n_uniform x iterations``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SeedBatch:
    """The seeds one pool contributes to one outer iteration (all arrays of length n)."""
    pool_id: int               # POOL_* of kernels/pmc/constants.h
    positions: np.ndarray      # (n, 2) raster points of the seed paths (where a flushed seed is paid)
    f: np.ndarray              # (n, 3) rgb energy f/p of each seed's path (redistributed classes only)
    W: np.ndarray              # (n,) its luminance
    R: np.ndarray              # (n,) regeneration weight carried into every deposit
    path_class: np.ndarray     # (n,) PATH_CLASS_* of each seed's path (0: no path)
    recorder: object = None    # recorder(indices, slots, R_deposit): re-trace seeds `indices` into slots
    split: np.ndarray = None   # (n, 3) or None: the split classes' energies x R, splatted when traced
    info: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.W.shape[0])

    def paid_energy(self) -> np.ndarray:
        """(n, 3): what each seed contributes when paid at its raster point instead of redistributed — f R,
        plus its split classes' energies (PMCERE.seed_image: the seeds' own path-tracing estimate)."""
        e = self.f * self.R[:, None]
        return e + self.split if self.split is not None else e

    def record(self, indices, slots, R_deposit):
        """Re-trace seeds ``indices`` into population ``slots``; their headers carry ``R_deposit`` (the
        weight every deposit of the chain is multiplied by: R, or 1 when R entered the chain count)."""
        self.recorder(np.asarray(indices), np.asarray(slots), np.asarray(R_deposit, np.float32))


class Pool:
    """A regeneration pool. Subclasses implement :meth:`draw`."""
    name = "pool"
    pool_id = 0

    def draw(self, s: int, driver) -> SeedBatch:  # pragma: no cover - interface
        raise NotImplementedError

    def stats(self) -> dict:
        return {}


def pixel_seed_batch(driver, pool_id: int, positions: np.ndarray, R: np.ndarray, info=None) -> SeedBatch:
    """Trace eye seeds through raster positions (SEED_MODE_ENERGY) and wrap them as a SeedBatch whose
    recorder re-traces them (SEED_MODE_RECORD with the same path ids)."""
    pop = driver.population
    ids = driver.new_path_ids(positions.shape[0])
    f, W, split, cls, sig = pop.trace_energies(positions, ids, R, pool_id, driver.split_mask)
    driver.note_split_energy(split, R)
    split_rgb = split[:, :3] * np.asarray(R, np.float64)[:, None]   # splatted with the pixel's R (before w_E)
    # the caustics pool's weight of eye seeds in its class (a function of the traced path; a constant
    # fixed before sampling, or with caustic_weights="balance" the path's own w_E(x) from the kernel):
    # R = R_pixel x (w_E if in the class else 1). The split classes' energies,
    # splatted above with R_pixel, never are in the class (settings check).
    R = np.asarray(R, np.float64) * driver.eye_seed_weights(sig, pop.last_weights)

    def recorder(idx, slots, R_dep, positions=positions, ids=ids):  # R_dep: the final R (or 1)
        pop.record(positions[idx], ids[idx], R_dep, pool_id, driver.split_mask, slots)

    return SeedBatch(pool_id=pool_id, positions=positions, f=f, W=W, R=R, path_class=cls, recorder=recorder,
                     split=split_rgb, info=info or {})
