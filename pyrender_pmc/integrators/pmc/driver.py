"""PMC-ER-E driver: the only s/t loop (docs/pmc.md).

Outer iteration s: every pool draws and traces its seeds (their energies); the driver fixes each seed's
chain count and the order in which seeds start. Inner step t: free slots start the next chains (every
chain of a seed starts as soon as slots allow, each from the seed path itself), every alive member makes K
mutations (pmc_mutate), the roulette eliminates, α adapts. Iterations overlap: the next one's seeds start
while the previous one's chains still run. The render ends by draining: no new seeds, every started seed's
chains run until the roulette stops them. Seeds never reached (a T cap, Ctrl-C) are paid their energy at
their own raster point; which seeds those are depends only on the fixed order, never on their values.
"""
from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import replace

import numpy as np

from ...errors import PyrenderPMCError
from . import constants as K
from .elimination import eliminate as roulette
from .perturbations import NAMES as PERTURB_NAMES, enabled_mask
from .pools import CausticsPool, caustic_weights, in_caustic_class, make_pools
from .population import Population
from .prepass import estimate_mean_energy
from .settings import PMCSettings

log = logging.getLogger("pyrender_pmc")

CLASS_BITS = [K.PATH_CLASS_EMITTER, K.PATH_CLASS_DIRECT, K.PATH_CLASS_DIFFUSE, K.PATH_CLASS_CAUSTIC,
              K.PATH_CLASS_GLASS]
CLASS_NAMES = {b: n for n, b in K.PATH_CLASSES.items()}


class PMCERE:
    """Population Monte Carlo energy redistribution with equal deposition on one DeviceScene."""

    # test hook (tests/test_regeneration.py): added to the light seeds' weight w_L, so that
    # w_E + w_L = 1 + PLANTED_WEIGHT_ERROR on the caustic class. Always 0 outside tests.
    PLANTED_WEIGHT_ERROR = 0.0

    def __init__(self, dscene, settings: PMCSettings, seed: int = 0, defines=None, pools=None):
        self.settings = settings.validate()
        self.ds = dscene
        self.seed = int(seed)
        if not 0 <= self.seed < 2 ** 32:
            raise PyrenderPMCError(f"seed must be in [0, 2^32), got {seed}")
        self.rng = np.random.default_rng([self.seed, 0x504D43])
        self.width, self.height = dscene.width, dscene.height
        self.n_pixels = self.width * self.height
        self.enabled = enabled_mask(settings)
        self.split_mask = K.class_mask(settings.pt_classes)
        self.population = pop = Population(dscene, settings.population, self.seed, len(settings.radii), defines)
        self.maxv = pop.maxv
        cl = pop.cl
        C = pop.ctx.context
        self.n_comp = len(settings.radii)
        self.radii_buf = cl.Buffer(C, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                                   hostbuf=np.asarray(settings.radii, np.float32))
        self.alpha = np.full(self.n_comp, 1.0 / self.n_comp)
        self.alpha_buf = cl.Buffer(C, cl.mem_flags.READ_ONLY, 4 * self.n_comp)
        self.write_alpha()
        self.pools = pools if pools is not None else make_pools(settings)
        self.caustics_pool = next((p for p in self.pools if isinstance(p, CausticsPool)), None)
        if self.caustics_pool is not None and set(settings.pt_classes) & {"diffuse", "caustic"}:
            raise PyrenderPMCError("the caustics pool shares the caustic class with the eye seeds' redistributed "
                                   "paths: pt_classes must not contain 'diffuse' or 'caustic'")
        if self.caustics_pool is not None:
            caustic_weights(settings.caustic_weights, 1.0, 1, 1, 1)   # "not implemented" before any work
        # caustic_weights="balance": per-path weights from the seed kernels (kernels/pmc/technique_pdf.h),
        # with N_E = eye positions per pixel per iteration (a setting: N_uniform + N_variance / N_pixels)
        self.balance = self.caustics_pool is not None and settings.caustic_weights == "balance"
        if self.balance:
            n_E = sum(getattr(p, "n_uniform", 0) + getattr(p, "n_variance", 0) / self.n_pixels for p in self.pools
                      if p is not self.caustics_pool)
            pop.balance = (float(n_E), float(settings.n_caustics))
        self.R_G2C = None
        self.w_E, self.w_L = 1.0, 0.0   # caustic-class weights (fixed after the pre-pass, before any seed)
        self.light_scale = 1.0           # factor on the light seeds' energies ("paper" weights)
        self.e_d = None
        self.E_mean = None
        self.next_path_id = 0
        self.next_chain = 1
        # the seed table, all iterations: global arrays
        self.batches = []                       # SeedBatch per (iteration, pool)
        self.seed_batch = np.zeros(0, np.int64)  # which batch
        self.seed_local = np.zeros(0, np.int64)  # index inside it
        self.seed_energy = np.zeros(0)           # W x R: the energy the seed is owed
        self.seed_nc = np.zeros(0, np.int64)
        self.seed_deposited = np.zeros(0)
        self.seed_done = np.zeros(0, np.int64)   # chains finished
        self.seed_state = np.zeros(0, np.int8)   # 0 not reached, 1 started (chains), 2 paid by the flush
        self.order = np.zeros(0, np.int64)       # start order of the current iteration (global indices)
        self.cursor = 0
        self.pending = deque()                   # [seed index, chains not yet started]
        self.iterations = 0
        self.flush_image = np.zeros((self.height, self.width, 3))
        self.exact = True
        n_slots = K.PERTURB_COUNT_SLOTS
        self.pert = np.zeros((n_slots, 5))      # tried, valid, sum a, displacement x a, energy
        self.cls = {b: np.zeros(6) for b in CLASS_BITS + [0]}  # mutations, sum a, energy, chains, valid, displacement x a
        self.stats = {"seeds_traced": 0, "seeds_started": 0, "seeds_flushed": 0, "chains": 0,
                      "mutations_tried": 0, "mutations_accepted": 0.0, "energy_seeded": 0.0,
                      "energy_deposited": 0.0, "energy_flushed": 0.0, "energy_split": 0.0,
                      "per_component": [], "alpha_trajectory": [], "steps": 0, "drain_steps": 0,
                      "iteration_steps": [], "seconds": {"prepass": 0.0, "seeding": 0.0, "mutation": 0.0,
                                                         "elimination": 0.0, "drain": 0.0}}

    # -- helpers used by the pools ---------------------------------------------------------------
    def new_path_ids(self, n: int) -> np.ndarray:
        ids = np.arange(self.next_path_id, self.next_path_id + n, dtype=np.uint64)
        self.next_path_id += n
        return ids

    def eye_seed_weights(self, sig, w_path=None) -> np.ndarray:
        """The factor of an eye seed's R from the caustics pool: w_E in the caustic class, else 1 (w_E: the
        constant, or with caustic_weights="balance" the path's own w_E(x), `w_path` from the kernel)."""
        sig = np.asarray(sig)
        if self.caustics_pool is None:
            return np.ones(sig.shape[0])
        return np.where(in_caustic_class(sig), np.asarray(w_path) if self.balance else self.w_E, 1.0)

    def note_split_energy(self, split, R):
        self.stats["energy_split"] += float((split[:, 3] * np.asarray(R, np.float64)).sum())

    def write_alpha(self):
        cdf = np.cumsum(self.alpha).astype(np.float32)
        cdf[-1] = 1.0
        self.population.cl.enqueue_copy(self.population.queue, self.alpha_buf, cdf)

    @property
    def members(self):
        return self.population.members

    # -- pre-pass ---------------------------------------------------------------------------------
    def estimate_mean_energy(self):
        t0 = time.perf_counter()
        self.E_mean = estimate_mean_energy(self)
        self.e_d = self.E_mean / self.settings.M
        self.stats["seconds"]["prepass"] += time.perf_counter() - t0
        self.stats["E_mean"] = self.E_mean
        self.stats["e_d"] = self.e_d
        if self.caustics_pool is not None:
            self.w_E, self.w_L, n_expect, self.light_scale = caustic_weights(self.settings.caustic_weights, self.R_G2C, self.n_pixels,
                                                           self.settings.n_uniform, self.settings.n_caustics)
            self.w_L += self.PLANTED_WEIGHT_ERROR
            per_path = self.balance   # the weights are the paths' own (NaN constants): report None
            self.stats.update({"caustic_w_E": None if per_path else self.w_E,
                               "caustic_w_L": None if per_path else self.w_L, "N_expect": n_expect,
                               "caustic_N_E": self.population.balance[0] if per_path else None,
                               "caustic_light_scale": self.light_scale})

    # -- outer iteration ----------------------------------------------------------------------------
    def start_iteration(self):
        """Draw every pool's seeds for the next iteration, fix their chain counts and start order."""
        t0 = time.perf_counter()
        s = self.iterations
        first = self.seed_energy.size
        for pool in self.pools:
            b = pool.draw(s, self)
            bi = len(self.batches)
            self.batches.append(b)
            n = b.n
            self.stats["seeds_traced"] += n
            if self.settings.r_mode == "quantum":
                mean_chains = b.W / (self.settings.M * self.e_d)
            else:
                mean_chains = b.W * b.R / (self.settings.M * self.e_d)
            nc = np.floor(self.rng.random(n) + mean_chains).astype(np.int64)
            self.seed_batch = np.concatenate([self.seed_batch, np.full(n, bi)])
            self.seed_local = np.concatenate([self.seed_local, np.arange(n)])
            self.seed_energy = np.concatenate([self.seed_energy, b.W * b.R])
            self.seed_nc = np.concatenate([self.seed_nc, nc])
            self.seed_deposited = np.concatenate([self.seed_deposited, np.zeros(n)])
            self.seed_done = np.concatenate([self.seed_done, np.zeros(n, np.int64)])
            self.seed_state = np.concatenate([self.seed_state, np.zeros(n, np.int8)])
        last = self.seed_energy.size
        # the start order: a permutation drawn independently of every value
        self.order = first + self.rng.permutation(last - first)
        self.cursor = 0
        self.iterations += 1
        self.stats["iteration_steps"].append(0)
        self.stats["seconds"]["seeding"] += time.perf_counter() - t0

    def iteration_exhausted(self) -> bool:
        return self.cursor >= self.order.size and not self.pending

    def flush_unreached(self):
        """Pay every seed of the current iteration that has not started its energy at its raster point
        (the T cap, Ctrl-C). Which seeds those are depends on the fixed order only."""
        rest = self.order[self.cursor:]
        self.cursor = self.order.size
        if rest.size == 0:
            return
        self.seed_state[rest] = 2
        for bi in np.unique(self.seed_batch[rest]):
            sel = rest[self.seed_batch[rest] == bi]
            b = self.batches[bi]
            loc = self.seed_local[sel]
            self._splat(self.flush_image, b.positions[loc], b.f[loc] * b.R[loc, None])
        self.stats["seeds_flushed"] += int(rest.size)
        self.stats["energy_flushed"] += float(self.seed_energy[rest].sum())

    def _splat(self, img, positions, values):
        """Add values (n,) or (n, C) into img (H, W) or (H, W, C) at the pixels of raster positions (n, 2):
        the pixel filter of the flush, the seed image and the maps (the box of the pixel the point falls in,
        clamped to the image)."""
        if len(positions) == 0:
            return
        ix = np.clip(np.floor(positions[:, 0]).astype(np.int64), 0, self.width - 1)
        iy = np.clip(np.floor(positions[:, 1]).astype(np.int64), 0, self.height - 1)
        flat, n = iy * self.width + ix, self.width * self.height
        v = np.asarray(values, np.float64)
        if v.ndim == 1:
            img += np.bincount(flat, v, n).reshape(img.shape)
        else:
            img += np.stack([np.bincount(flat, v[:, c], n) for c in range(v.shape[1])], -1).reshape(img.shape)

    # -- inner step ---------------------------------------------------------------------------------
    def regenerate(self, new_seeds: bool = True):
        """Start chains in free slots: pending chains of started seeds first, then the next seeds."""
        t0 = time.perf_counter()
        m = self.members
        free = np.nonzero(m["alive"] == 0)[0]
        fill_slots, fill_seeds = [], []
        k = 0
        # chains of seeds already started first (FIFO), then new seeds in their start order, each with all
        # its chains (the part that does not fit waits at the head of the FIFO)
        while k < free.size and self.pending:
            entry = self.pending[0]
            take = min(entry[1], free.size - k)
            fill_slots.append(free[k:k + take])
            fill_seeds.append(np.full(take, entry[0]))
            k += take
            entry[1] -= take
            if entry[1] == 0:
                self.pending.popleft()
        if k < free.size and new_seeds and self.cursor < self.order.size:
            # vectorised over seeds: seeds start in order until their chains fill the free slots (a seed
            # without chains is started where it stands in the order)
            room = free.size - k
            nxt = self.order[self.cursor:]
            nc = self.seed_nc[nxt]
            cum = np.cumsum(nc)
            j = int(np.searchsorted(cum, room, side="left"))   # first seed whose chains reach the room
            n_start = min(j + 1, nxt.size)
            started = nxt[:n_start]
            self.cursor += n_start
            self.seed_state[started] = 1
            self.stats["seeds_started"] += int(n_start)
            self.stats["energy_seeded"] += float(self.seed_energy[started].sum())
            self.stats["chains"] += int(nc[:n_start].sum())
            chain_seeds = np.repeat(started, nc[:n_start])
            take = min(room, chain_seeds.size)
            fill_slots.append(free[k:k + take])
            fill_seeds.append(chain_seeds[:take])
            k += take
            if chain_seeds.size > take:          # the last started seed's chains that did not fit
                self.pending.append([int(started[-1]), int(chain_seeds.size - take)])
        if fill_slots:
            slots = np.concatenate(fill_slots)
            seeds = np.concatenate(fill_seeds).astype(np.int64)
            want = np.empty(seeds.size, np.float64)
            sb = self.seed_batch[seeds]
            for bi in np.unique(sb):
                sel = sb == bi
                b = self.batches[bi]
                loc = self.seed_local[seeds[sel]]
                R_dep = b.R[loc] if self.settings.r_mode == "quantum" else np.ones(loc.size)
                b.record(loc, slots[sel], R_dep)
                want[sel] = b.W[loc]
            h = self.population.headers()[slots]
            if not np.allclose(h["energy"], want, rtol=1e-4, atol=0) or np.any(h["n_vertices"] <= 0):
                raise PyrenderPMCError("PMC seed re-trace differs from its energy pass (non-deterministic "
                                       "kernel on this device?)")
            ids = np.arange(self.next_chain, self.next_chain + slots.size, dtype=np.uint64)
            self.next_chain += slots.size
            m["alive"][slots] = 1
            m["multiplier"][slots] = 1.0
            m["steps"][slots] = 0
            m["seed_index"][slots] = seeds
            m["chain_id_lo"][slots] = (ids & 0xFFFFFFFF).astype(np.uint32)
            m["chain_id_hi"][slots] = (ids >> 32).astype(np.uint32)
            m["deposited"][slots] = 0.0
            m["path_class"][slots] = h["path_class"]
        self.stats["seconds"]["seeding"] += time.perf_counter() - t0

    def mutate(self):
        t0 = time.perf_counter()
        m = self.members
        dep0 = m["deposited"].astype(np.float64)
        cs = self.population.mutate(self.settings.mutations, self.e_d, self.radii_buf, self.alpha_buf, self.enabled)
        alive = m["alive"] == 1
        ms, ms2 = m["stats"][alive].astype(np.float64), m["stats2"][alive].astype(np.float64)
        kind, pcl = m["perturbation"][alive], m["path_class"][alive]
        dep = m["deposited"][alive].astype(np.float64) - dep0[alive]
        np.add.at(self.pert, (kind, 0), ms[:, 0])
        np.add.at(self.pert, (kind, 1), ms[:, 3])
        np.add.at(self.pert, (kind, 2), ms[:, 1])
        np.add.at(self.pert, (kind, 3), ms2[:, 0])
        np.add.at(self.pert, (kind, 4), dep)
        for b in self.cls:
            sel = pcl == b
            if np.any(sel):
                self.cls[b] += [ms[sel, 0].sum(), ms[sel, 1].sum(), dep[sel].sum(), 0, ms[sel, 3].sum(), ms2[sel, 0].sum()]
        self.stats["mutations_tried"] += int(ms[:, 0].sum())
        self.stats["mutations_accepted"] += float(ms[:, 1].sum())
        self.stats["seconds"]["mutation"] += time.perf_counter() - t0
        return cs

    def eliminate(self):
        t0 = time.perf_counter()
        m = self.members
        alive = np.nonzero(m["alive"] == 1)[0]
        if alive.size:
            tried = np.maximum(m["stats"][alive, 0], 1.0)
            acc = m["stats"][alive, 1] / tried
            cont, mult = roulette(self.settings.elimination, self.settings.eliminate, acc, m["multiplier"][alive],
                                  self.rng.random(alive.size), self.settings.min_continue, self.settings.max_continue)
            m["multiplier"][alive] = mult.astype(np.float32)
            stop = alive[~cont]
            if stop.size:
                self._finish(stop)
        self.stats["seconds"]["elimination"] += time.perf_counter() - t0

    def _finish(self, slots):
        m = self.members
        seeds = m["seed_index"][slots].astype(np.int64)
        dep = m["deposited"][slots].astype(np.float64)
        np.add.at(self.seed_deposited, seeds, dep)
        np.add.at(self.seed_done, seeds, 1)
        for b, c in zip(*np.unique(m["path_class"][slots], return_counts=True)):
            self.cls.setdefault(int(b), np.zeros(6))[3] += c
        self.stats["energy_deposited"] += float(dep.sum())
        m["alive"][slots] = 0
        m["deposited"][slots] = 0.0
        m["seed_index"][slots] = -1

    def adapt(self, cs):
        """α_c ∝ α_c · (energy moved off the pixel per proposal of component c), mixed with the floor so
        that no component dies: α = floor + (1 - n floor) α'."""
        tried = np.maximum(cs[:, 0], 1.0)
        eff = cs[:, 2] / tried
        if not np.any(eff > 0):
            return
        a = self.alpha * eff
        a = a / a.sum()
        floor = min(self.settings.alpha_floor, 1.0 / self.n_comp)
        self.alpha = floor + (1 - self.n_comp * floor) * a
        self.write_alpha()

    def step(self, new_seeds=True):
        self.regenerate(new_seeds)
        if not np.any(self.members["alive"] == 1):
            return False
        cs = self.mutate()
        self.eliminate()
        if self.settings.adapt_alpha == "online":
            self.adapt(cs)
        self.stats["per_component"].append(cs[:, :3].tolist())
        self.stats["alpha_trajectory"].append(self.alpha.tolist())
        self.stats["steps"] += 1
        return True

    def drain(self):
        """No new seeds: the chains of every started seed (pending ones included) run until stopped."""
        t0 = time.perf_counter()
        while self.pending or np.any(self.members["alive"] == 1):
            self.step(new_seeds=False)
            self.stats["drain_steps"] += 1
        self.stats["seconds"]["drain"] += time.perf_counter() - t0

    # -- the loop -------------------------------------------------------------------------------------
    def run(self, progress=None, deadline=None, drain=True):
        """Render: iterations until S (default 1 without a deadline) or until the deadline would be
        passed, each iteration's pool used up (or cut at T steps, its unreached seeds paid), then drain
        (the policy: schedule.PMCSchedule; the loop and Ctrl-C: pyrender_pmc/integrators/loop.py).
        ``progress(s, t, S, elapsed)`` is called after every inner step. Returns True when interrupted by
        Ctrl-C (the image is still unbiased: docs/pmc.md)."""
        from ..loop import run
        from .schedule import PMCSchedule
        return run(PMCSchedule(self, drain=drain, progress=progress), deadline)

    def run_seeds_only(self, S=None):
        """Draw and trace S iterations of seeds (default settings.S, else 1) and pay every seed its energy at
        its raster point, without chains: the image is then :meth:`seed_image`, the path-tracing estimate of
        the pools (tests: the independent control-variate mean of pyrender_pmc/testing/agreement.py)."""
        S = S if S is not None else (self.settings.S or 1)
        if self.e_d is None:
            self.estimate_mean_energy()
        for _ in range(int(S)):
            self.start_iteration()
            self.flush_unreached()
        self.stats["S"] = self.iterations
        self.finish_stats()

    def run_pilot(self):
        """Exact mode: adapt α on a separate pilot population whose deposits are discarded, then freeze it."""
        pilot = PMCERE(self.ds, replace(self.settings, adapt_alpha="online", S=1, T=self.settings.pilot_steps),
                       seed=self.seed ^ 0x9170, defines=self.population.defines)
        pilot.e_d, pilot.E_mean = self.e_d, self.E_mean
        pilot.run(drain=False)
        self.alpha = pilot.alpha.copy()
        self.stats["pilot_alpha"] = self.alpha.tolist()
        self.write_alpha()

    # -- results --------------------------------------------------------------------------------------
    def image(self):
        """The estimate: (deposits + flushed seeds' energies) / (n_uniform x iterations)."""
        img = self.population.splat_image() + self.flush_image
        return (img / float(max(self.iterations, 1) * self.settings.n_uniform)).astype(np.float32)

    def seed_image(self):
        """The same seeds' own path-tracing estimate, on the image's scale: every seed drawn so far paid f R at
        its raster point, plus the split classes. Its expectation is the image's when the pools are exact
        (docs/pmc.md); image() - seed_image() is what the chains moved (zero in expectation when they are
        exact, and far less noisy than either alone: the tests' control variate)."""
        img = np.zeros((self.height, self.width, 3))
        for b in self.batches:
            self._splat(img, b.positions, b.paid_energy())
        return (img / float(max(self.iterations, 1) * self.settings.n_uniform)).astype(np.float32)

    def seed_records(self):
        """(energy owed W R, energy deposited) per started seed whose chains all finished (n, 2)."""
        done = (self.seed_state == 1) & (self.seed_done == self.seed_nc)
        return np.stack([self.seed_energy[done], self.seed_deposited[done]], -1)

    def rays(self):
        return self.population.rays()

    def maps(self) -> dict:
        """HxW maps (pyrender_pmc/maps.py): the variance pool's last β, the seeds per pixel of all pools and
        iterations, and the caustics pool's kept light seeds per pixel."""
        H, W = self.height, self.width
        counts = np.zeros((H, W))
        caustic = np.zeros((H, W))
        for b in self.batches:
            if not b.n:
                continue
            self._splat(counts, b.positions, np.ones(b.n))
            if b.pool_id == K.POOL_CAUSTICS:
                self._splat(caustic, b.positions, np.ones(b.n))
        out = {"seed_counts": counts}
        beta = next((p.beta for p in self.pools if getattr(p, "beta", None) is not None), None)
        if beta is not None:
            out["beta"] = np.asarray(beta, np.float64)
        if self.caustics_pool is not None:
            out["caustic_seeds"] = caustic
        return out

    def finish_stats(self):
        s = self.stats
        tried_total = self.pert[:, 0].sum()
        per = {}
        for bit, name in PERTURB_NAMES.items():
            row = self.pert[bit]
            if bit == K.PERTURB_NONE or self.enabled & bit:
                per[name] = {"tried": int(row[0]), "valid": int(row[1]), "accepted": float(row[2]),
                             "mean_displacement_px": float(row[3] / row[2]) if row[2] > 0 else 0.0,
                             "energy_deposited": float(row[4])}
        s["perturbations"] = per
        for name, d in per.items():
            if name == "not_perturbable":
                s["not_perturbable"] = d["tried"]
            else:
                s[f"{name}_tried"], s[f"{name}_accepted"] = d["tried"], d["accepted"]
        for name in ("lens", "caustic", "lens_new"):
            s.setdefault(f"{name}_tried", 0)
            s.setdefault(f"{name}_accepted", 0.0)
        s["path_classes"] = {CLASS_NAMES.get(b, "none"): {"mutations": int(v[0]), "valid": int(v[4]),
                                                          "accepted": float(v[1]),
                                                          "mean_displacement_px": float(v[5] / v[1]) if v[1] > 0 else 0.0,
                                                          "energy_deposited": float(v[2]), "chains": int(v[3])}
                             for b, v in self.cls.items() if v.any()}
        total_dep = self.pert[:, 4].sum()
        s["unmovable_energy_share"] = float(self.pert[K.PERTURB_NONE, 4] / total_dep) if total_dep > 0 else 0.0
        s["unmovable_mutation_share"] = float(self.pert[K.PERTURB_NONE, 0] / tried_total) if tried_total else 0.0
        s["pt_classes"] = list(self.settings.pt_classes)
        s["pools"] = {p.name: p.stats() for p in self.pools}
        if self.caustics_pool is not None:
            st = s["pools"]["caustics"]
            st["yield"] = st["seeds_kept"] / st["light_paths"] if st["light_paths"] else 0.0
        s["maps"] = self.maps()
        Rs = [b.R for b in self.batches if b.n]
        s["R_range"] = [float(min(r.min() for r in Rs)), float(max(r.max() for r in Rs))] if Rs else [1.0, 1.0]
        s["iterations"] = self.iterations
