"""PMC-ER-E driver: energy pre-pass, population of chains on the device, s/t loops, Russian-roulette
elimination, stratified regeneration and adaptation of the mixture weights α.

The estimator and why it is unbiased are in docs/pmc.md. Python decides (which slots to regenerate,
which members stop, α); every path operation is a kernel launch over the whole population.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .. import layout
from ..errors import PyrenderPMCError
from ..program import get_program
from .path import PathTracer


@dataclass
class PMCSettings:
    population: int = 5000
    mutations: int = 20             # K: mutations per member per inner step
    radii: tuple = (5.0, 10.0, 50.0)  # lens-perturbation mixture components: radius d_c in pixels
    eliminate: float = 0.4          # q: expected fraction of the population stopped per inner step
    S: int = 1                      # outer iterations (one stratified pool each)
    T: int | None = None            # inner steps per outer iteration (None: enough to consume the pool)
    spp_estimate: int = 16          # pre-pass samples per pixel for the mean path energy Ẽ
    n_uniform: int = 1              # stratified pool positions per pixel per outer iteration
    lens: str = "veach"
    perturbations: tuple = ("lens", "caustic")  # which of Veach's perturbations run (paths of the other form stay put)
    regeneration: str = "stratified"
    adapt_alpha: str = "online"     # "online" (consistent), "pilot" (exact: α frozen after a discarded pilot), "off"
    alpha_floor: float = 0.05
    pilot_steps: int = 4
    min_continue: float = 0.1       # smallest continue probability of the elimination roulette

    def validate(self):
        if self.population <= 0 or self.mutations <= 0:
            raise PyrenderPMCError("population and mutations must be positive")
        if not (0 < self.eliminate < 1):
            raise PyrenderPMCError(f"eliminate must be in (0, 1), got {self.eliminate}")
        bad = set(self.perturbations) - {"lens", "caustic"}
        if bad or not self.perturbations:
            raise PyrenderPMCError(f"perturbations must be a non-empty subset of ('lens', 'caustic'), got {self.perturbations!r}")
        if self.lens != "veach":
            raise PyrenderPMCError(f"lens={self.lens!r} is not implemented (available: 'veach')")
        if self.regeneration != "stratified":
            raise PyrenderPMCError(f"regeneration={self.regeneration!r} is not implemented (available: 'stratified')")
        if self.adapt_alpha not in ("online", "pilot", "off"):
            raise PyrenderPMCError(f"adapt_alpha must be 'online', 'pilot' or 'off', got {self.adapt_alpha!r}")
        if any(r <= 0.1 for r in self.radii):
            raise PyrenderPMCError("every radius must exceed the smallest lens radius 0.1 px")

    @property
    def M(self) -> float:
        """Expected mutations per chain: K / q."""
        return self.mutations / self.eliminate


class PMCERE:
    """Population Monte Carlo energy redistribution with equal deposition on one DeviceScene."""

    def __init__(self, dscene, settings: PMCSettings, seed: int = 0, defines=None):
        import pyopencl as cl
        settings.validate()
        self.cl = cl
        self.ds = dscene
        self.ctx = dscene.ctx
        self.set = settings
        self.seed = int(seed) & 0xFFFFFFFF
        self.rng = np.random.default_rng([self.seed, 0x504D43])
        W, H = self.ds.width, self.ds.height
        self.n_pixels = W * H
        self.maxv = int(self.ds.info["max_segments"][0]) + 1
        defines = {"MAX_PATH_VERTICES": self.maxv, **(defines or {})}
        self.prg_seed = get_program(self.ctx, "pmc/seed.cl", defines)
        self.prg_mut = get_program(self.ctx, "pmc/mutate.cl", defines)
        self.k_seed = self.prg_seed.kernel("pmc_seed")
        self.k_seed_dep = self.prg_seed.kernel("pmc_seed_deposit")
        self.k_copy = self.prg_seed.kernel("pmc_copy_paths")
        self.k_mut = self.prg_mut.kernel("pmc_mutate")
        self.k_rem = self.prg_mut.kernel("pmc_deposit_remainder")
        P = settings.population
        mf = cl.mem_flags
        C = self.ctx.context
        vsize = P * self.maxv * layout.PATH_VERTEX.itemsize
        self.verts = cl.Buffer(C, mf.READ_WRITE, vsize)
        self.prop = cl.Buffer(C, mf.READ_WRITE, vsize)
        self.seed_verts = cl.Buffer(C, mf.READ_WRITE, vsize)
        hsize = P * layout.PATH_HEADER.itemsize
        self.hdr = cl.Buffer(C, mf.READ_WRITE, hsize)
        self.seed_hdr = cl.Buffer(C, mf.READ_WRITE, hsize)
        self.members = np.zeros(P, layout.MEMBER_STATE)
        self.members_buf = cl.Buffer(C, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=self.members)
        self.n_comp = len(settings.radii)
        self.radii_buf = cl.Buffer(C, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.asarray(settings.radii, np.float32))
        self.alpha = np.full(self.n_comp, 1.0 / self.n_comp)
        self.alpha_buf = cl.Buffer(C, mf.READ_ONLY, 4 * self.n_comp)
        self.comp_stats = np.zeros((P, self.n_comp, 4), np.float32)
        self.comp_buf = cl.Buffer(C, mf.READ_WRITE, self.comp_stats.nbytes)
        self.splat = cl.Buffer(C, mf.READ_WRITE, self.n_pixels * 16)
        cl.enqueue_fill_buffer(self.ctx.queue, self.splat, np.float32(0), 0, self.n_pixels * 16)
        self.ray_buf = cl.Buffer(C, mf.READ_WRITE, max(P, 1) * 4)
        cl.enqueue_fill_buffer(self.ctx.queue, self.ray_buf, np.uint32(0), 0, max(P, 1) * 4)
        self.scene_args = self.ds.args()
        self._live = []
        # bookkeeping
        self.next_chain = 1
        self.next_seed_id = 0
        self.seed_energy = np.zeros(P)       # luminance energy of each slot's seed (for conservation stats)
        self.stats = {"seeds_traced": 0, "seeds_flushed": 0, "chains": 0, "mutations_tried": 0,
                      "mutations_accepted": 0.0, "lens_tried": 0, "lens_accepted": 0.0, "caustic_tried": 0, "caustic_accepted": 0.0,
                      "not_perturbable": 0,
                      "energy_seeded": 0.0, "energy_deposited": 0.0, "per_component": [],
                      "alpha_trajectory": [], "seconds": {}}
        self.seed_records = []               # (seed energy, deposited) per finished seed, for the conservation test
        self._member_seed = np.full(P, -1, np.int64)
        self._seed_dep = {}
        self.e_d = None
        self.E_mean = None

    # -- helpers --------------------------------------------------------------------------------------
    LOCAL = 64

    def _launch(self, kernel, n, *args):
        """Launch over n items with a fixed work-group size: PoCL compiles a kernel once per launch
        geometry, so varying global sizes with an automatic local size recompile (~0.3 s) every time.
        Every kernel here returns early for ids >= n."""
        g = ((int(n) + self.LOCAL - 1) // self.LOCAL) * self.LOCAL
        kernel(self.ctx.queue, (g,), (self.LOCAL,), *args)

    def _buf(self, a):
        """A temporary read-only device copy of a small host array, kept alive until _sync(): PoCL frees
        a released buffer at once even while an enqueued kernel still reads it (seen here as
        segfaults and garbage reads), so temporaries must outlive their launches."""
        cl = self.cl
        a = np.ascontiguousarray(a)
        if a.nbytes == 0:
            a = np.zeros(1, a.dtype)
        b = cl.Buffer(self.ctx.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=a)
        self._live.append(b)
        return b

    def _sync(self):
        self.ctx.queue.finish()
        self._live.clear()

    def _write_alpha(self):
        cdf = np.cumsum(self.alpha).astype(np.float32)
        cdf[-1] = 1.0
        self.cl.enqueue_copy(self.ctx.queue, self.alpha_buf, cdf)

    def _push_members(self):
        self.cl.enqueue_copy(self.ctx.queue, self.members_buf, self.members)

    def _pull_members(self):
        self.cl.enqueue_copy(self.ctx.queue, self.members, self.members_buf)

    def _seed_ids(self, n):
        first = self.next_seed_id
        self.next_seed_id += n
        return np.uint64(first)

    def _chain_ids(self, n):
        ids = np.arange(self.next_chain, self.next_chain + n, dtype=np.uint64)
        self.next_chain += n
        return ids

    # -- pre-pass ----------------------------------------------------------------------------------------
    def estimate_mean_energy(self):
        """Ẽ: mean luminance of independent path-tracing samples (a separate pass, not redistributed)."""
        t0 = time.perf_counter()
        pt = PathTracer(self.ds, seed=self.seed ^ 0x5EED5EED)
        pt.run(self.set.spp_estimate)
        mean, _, _, _ = pt.read()
        lum = 0.212671 * mean[..., 0] + 0.715160 * mean[..., 1] + 0.072169 * mean[..., 2]
        self.E_mean = float(lum.mean())
        if not (self.E_mean > 0):
            raise PyrenderPMCError("the energy pre-pass found no light reaching the camera (Ẽ = 0)")
        self.e_d = self.E_mean / self.set.M
        self.stats["seconds"]["prepass"] = time.perf_counter() - t0
        self.stats["E_mean"] = self.E_mean
        self.stats["e_d"] = self.e_d

    # -- pools ------------------------------------------------------------------------------------------
    def stratified_pool(self):
        """N_uniform jittered positions per pixel (stratified on a grid when N_uniform is square), shuffled."""
        W = self.ds.width
        n = self.set.n_uniform
        g = int(round(math.sqrt(n)))
        ys, xs = np.divmod(np.arange(self.n_pixels), W)
        if g * g == n:
            sy, sx = np.divmod(np.arange(n), g)
            jx = (sx[None, :] + self.rng.random((self.n_pixels, n))) / g
            jy = (sy[None, :] + self.rng.random((self.n_pixels, n))) / g
        else:
            jx = self.rng.random((self.n_pixels, n))
            jy = self.rng.random((self.n_pixels, n))
        pos = np.stack([xs[:, None] + jx, ys[:, None] + jy], axis=-1).reshape(-1, 2).astype(np.float32)
        return pos[self.rng.permutation(pos.shape[0])]

    # -- regeneration -------------------------------------------------------------------------------------
    def regenerate(self, pool, cursor):
        """Fill free slots with chains of new seeds drawn from the pool; returns the new cursor."""
        cl, q = self.cl, self.ctx.queue
        for _ in range(8):  # seeds with zero chains leave their slot free: a few rounds
            free = np.nonzero(self.members["alive"] == 0)[0].astype(np.int32)
            take = min(free.size, pool.shape[0] - cursor)
            if take <= 0:
                return cursor
            slots = free[:take]
            pos = pool[cursor:cursor + take]
            cursor += take
            first = self._seed_ids(take)
            self._launch(self.k_seed, take, *self.scene_args, np.uint32(self.seed), np.uint64(first), self._buf(pos),
                        self._buf(slots), np.int32(take), self.seed_verts, self.seed_hdr, self.ray_buf)
            hdr = np.empty(self.set.population, layout.PATH_HEADER)
            cl.enqueue_copy(q, hdr, self.seed_hdr)
            W = hdr["energy"][slots].astype(np.float64)
            self.stats["seeds_traced"] += take
            self.stats["energy_seeded"] += float(W.sum())
            # ERPT's chain count: E[n_c] = W / (M e_d) = W / Ẽ chains of expected length M
            n_c = np.floor(self.rng.random(take) + W / (self.set.M * self.e_d)).astype(np.int64)
            start = slots[n_c > 0]
            self.seed_records.extend((w, 0.0) for w in W[n_c == 0])
            if start.size:
                self._launch(self.k_copy, start.size, self.seed_verts, self.seed_hdr, self.verts, self.hdr,
                            self._buf(start.astype(np.int32)), np.int32(start.size))
                ids = self._chain_ids(start.size)
                m = self.members
                m["alive"][start] = 1
                m["multiplier"][start] = 1.0
                m["chains_left"][start] = n_c[n_c > 0] - 1
                m["steps"][start] = 0
                m["chain_id_lo"][start] = (ids & 0xFFFFFFFF).astype(np.uint32)
                m["chain_id_hi"][start] = (ids >> 32).astype(np.uint32)
                m["deposited"][start] = 0.0
                self.seed_energy[start] = W[n_c > 0]
                self.stats["chains"] += int(n_c.sum())
            self._sync()
        return cursor

    # -- one inner step -----------------------------------------------------------------------------------
    def mutate(self):
        cl, q = self.cl, self.ctx.queue
        self._push_members()
        self.comp_stats[:] = 0
        cl.enqueue_copy(q, self.comp_buf, self.comp_stats)
        P = self.set.population
        enabled = (1 if "lens" in self.set.perturbations else 0) | (2 if "caustic" in self.set.perturbations else 0)
        self._launch(self.k_mut, P, *self.scene_args, np.uint32(self.seed), np.int32(self.set.mutations),
                   np.float32(self.e_d), self.radii_buf, self.alpha_buf, np.int32(self.n_comp), np.int32(enabled),
                   self.verts, self.hdr,
                   self.members_buf, self.prop, self.comp_buf, self.splat, self.ray_buf, np.int32(P))
        self._pull_members()
        cl.enqueue_copy(q, self.comp_stats, self.comp_buf)
        alive = self.members["alive"] == 1
        cs = self.comp_stats[alive].sum(axis=0)
        tried = int(self.members["stats"][alive, 0].sum())
        acc = float(self.members["stats"][alive, 1].sum())
        kind = self.members["applicable"][alive]
        ms = self.members["stats"][alive]
        self.stats["mutations_tried"] += tried
        self.stats["mutations_accepted"] += acc
        for name, k in (("lens", 1), ("caustic", 2)):
            self.stats[f"{name}_tried"] += int(ms[kind == k, 0].sum())
            self.stats[f"{name}_accepted"] += float(ms[kind == k, 1].sum())
        self.stats["not_perturbable"] += int(ms[kind == 0, 0].sum())
        return cs

    def eliminate(self):
        """Russian-roulette elimination: member i continues with probability c_i and then scales its
        quantum by (1 - q) / c_i. The base schedule (continue with 1 - q, state-independent) gives
        chains of expected length K / q; c_i prefers to stop well-explored members (high acceptance in
        this step), and the scaling keeps E[multiplier x alive] = (1 - q) per step whatever c_i is."""
        m = self.members
        alive = np.nonzero(m["alive"] == 1)[0]
        if alive.size == 0:
            return
        qe = self.set.eliminate
        tried = np.maximum(m["stats"][alive, 0], 1.0)
        acc = m["stats"][alive, 1] / tried
        score = 1.5 - acc
        c = np.clip((1 - qe) * score / score.mean(), self.set.min_continue, 1.0)
        cont = self.rng.random(alive.size) < c
        m["multiplier"][alive[cont]] *= ((1 - qe) / c[cont]).astype(np.float32)
        stop = alive[~cont]
        m["stats"][alive] = 0
        if stop.size == 0:
            return
        restart = stop[m["chains_left"][stop] > 0]
        for sl in stop:
            self._finish_chain(sl)
        free = stop[m["chains_left"][stop] <= 0]
        m["alive"][free] = 0
        if restart.size:
            self._launch(self.k_copy, restart.size, self.seed_verts, self.seed_hdr, self.verts, self.hdr,
                        self._buf(restart.astype(np.int32)), np.int32(restart.size))
            ids = self._chain_ids(restart.size)
            m["chains_left"][restart] -= 1
            m["multiplier"][restart] = 1.0
            m["steps"][restart] = 0
            m["chain_id_lo"][restart] = (ids & 0xFFFFFFFF).astype(np.uint32)
            m["chain_id_hi"][restart] = (ids >> 32).astype(np.uint32)
            self._sync()

    def _finish_chain(self, sl):
        d = float(self.members["deposited"][sl])
        self.stats["energy_deposited"] += d
        self._seed_dep[sl] = self._seed_dep.get(sl, 0.0) + d
        self.members["deposited"][sl] = 0.0
        if self.members["chains_left"][sl] <= 0:
            self.seed_records.append((float(self.seed_energy[sl]), self._seed_dep.pop(sl)))

    def adapt(self, cs):
        """α_c ∝ α_c · (energy moved off the pixel per proposal of component c), mixed with the floor so
        that no component dies: α = floor + (1 - n floor) α'."""
        tried = np.maximum(cs[:, 0], 1.0)
        eff = cs[:, 2] / tried
        if not np.any(eff > 0):
            return
        a = self.alpha * eff
        a = a / a.sum()
        floor = min(self.set.alpha_floor, 1.0 / self.n_comp)
        self.alpha = floor + (1 - self.n_comp * floor) * a  # every component keeps at least the floor
        self._write_alpha()

    def truncate(self):
        """End of render: each running chain deposits the expected remainder of its schedule at its
        current path: a member alive after the last elimination would make K more mutations for sure
        and then continue with probability 1 - q per step (multiplier-compensated), so it is owed
        m e_d R K / q, plus e_d R K / q for each chain not yet started (a weight fixed by the
        schedule, linear in the seed energy, independent of the path: unbiased)."""
        m = self.members
        alive = np.nonzero(m["alive"] == 1)[0].astype(np.int32)
        if alive.size == 0:
            return
        qe, K = self.set.eliminate, self.set.mutations
        hdr = np.empty(self.set.population, layout.PATH_HEADER)
        self.cl.enqueue_copy(self.ctx.queue, hdr, self.hdr)
        R = hdr["R"][alive].astype(np.float64)
        rem = self.e_d * R * (m["multiplier"][alive] + m["chains_left"][alive]) * K / qe
        self._launch(self.k_rem, alive.size, *self.scene_args, self.verts, self.hdr, self._buf(alive),
                   self._buf(rem.astype(np.float32)), np.int32(alive.size), self.splat)
        self._sync()
        for sl, r in zip(alive, rem):
            m["deposited"][sl] += r
            m["chains_left"][sl] = 0
            self._finish_chain(sl)
        m["alive"][alive] = 0

    def flush_pool(self, pool, cursor):
        """Pool positions never used as seeds: deposit their path-tracing estimates at their own pixels."""
        n = pool.shape[0] - cursor
        if n <= 0:
            return
        first = self._seed_ids(n)
        self._launch(self.k_seed_dep, n, *self.scene_args, np.uint32(self.seed), np.uint64(first),
                        self._buf(pool[cursor:]), np.int32(n), np.float32(1.0), self.splat)
        self._sync()
        self.stats["seeds_flushed"] += n

    # -- the loops ------------------------------------------------------------------------------------------
    def run(self, progress=None, deadline=None):
        st = self.set
        if self.e_d is None:
            self.estimate_mean_energy()
        self._write_alpha()
        if st.adapt_alpha == "pilot":
            self.run_pilot()
        P = st.population
        T = st.T if st.T is not None else max(1, int(math.ceil(st.n_uniform * self.n_pixels / (P * st.eliminate))))
        self.T = T
        t_mut = t_seed = 0.0
        interrupted = False
        self.pools_done = 0
        pool, cursor = None, 0
        try:
            for s in range(st.S):
                pool = self.stratified_pool()
                cursor = 0
                stop = False
                for t in range(T):
                    if deadline is not None and time.perf_counter() > deadline:
                        stop = True
                        break
                    t0 = time.perf_counter()
                    cursor = self.regenerate(pool, cursor)
                    t1 = time.perf_counter()
                    cs = self.mutate()
                    self.eliminate()
                    if st.adapt_alpha == "online":
                        self.adapt(cs)
                    self.stats["per_component"].append(cs[:, :3].tolist())
                    self.stats["alpha_trajectory"].append(self.alpha.tolist())
                    t_seed += t1 - t0
                    t_mut += time.perf_counter() - t1
                    if progress is not None:
                        progress(s, t, T)
                self.flush_pool(pool, cursor)
                self.pools_done += 1
                pool = None
                if stop:
                    break
        except KeyboardInterrupt:
            interrupted = True
            if pool is not None:  # every position of a started pool is owed its energy
                self.flush_pool(pool, cursor)
                self.pools_done += 1
        self.truncate()
        self.ctx.queue.finish()
        self.stats["S"], self.stats["T"], self.stats["pools"] = st.S, T, self.pools_done
        self.stats["seconds"].update({"seeding": t_seed, "mutation": t_mut})
        return interrupted

    def run_pilot(self):
        """Exact mode: adapt α on a separate pilot population whose deposits are discarded, then freeze it."""
        pilot = PMCERE(self.ds, PMCSettings(**{**self.set.__dict__, "adapt_alpha": "online", "S": 1,
                                               "T": self.set.pilot_steps}), seed=self.seed ^ 0x9170)
        pilot.e_d, pilot.E_mean = self.e_d, self.E_mean
        pilot._write_alpha()
        pool = pilot.stratified_pool()
        cursor = 0
        for _ in range(self.set.pilot_steps):
            cursor = pilot.regenerate(pool, cursor)
            pilot.adapt(pilot.mutate())
            pilot.eliminate()
        self.alpha = pilot.alpha.copy()
        self.stats["pilot_alpha"] = self.alpha.tolist()
        self._write_alpha()

    def image(self):
        """The estimate: splatted deposits / (pools x N_uniform) seeds per pixel."""
        out = np.empty((self.n_pixels, 4), np.float32)
        self.cl.enqueue_copy(self.ctx.queue, out, self.splat)
        img = out[:, :3].reshape(self.ds.height, self.ds.width, 3) / float(max(self.pools_done, 1) * self.set.n_uniform)
        return img.astype(np.float32)

    def rays(self):
        r = np.empty(self.set.population, np.uint32)
        self.cl.enqueue_copy(self.ctx.queue, r, self.ray_buf)
        return int(r.astype(np.uint64).sum())
