"""The s/t schedule of a PMC-ER-E render, one inner step at a time (docs/pmc.md).

:class:`PMCSchedule` decides, between the driver's inner steps, what comes next: cut the current outer
iteration (its T cap, or a deadline that would fall inside it: the unreached seeds are paid at their raster
points), start another iteration (until S, or with a time budget only if a whole one is expected to fit),
or stop; after the last step the started seeds' chains are drained. It is driven by the render loop
(pyrender_pmc/integrators/loop.py: the time budget's clock, the progress bar, Ctrl-C) through the
:class:`~pyrender_pmc.integrators.base.Steps` hooks, and does the work through the driver
(:class:`~pyrender_pmc.integrators.pmc.driver.PMCERE`: start_iteration, step, flush_unreached, drain).
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ..base import Steps

log = logging.getLogger("pyrender_pmc")


class PMCSchedule(Steps):
    """The iteration / deadline / drain policy over one PMCERE driver.

    ``drain``: after the last step run the started seeds' chains until the roulette stops them (False:
    leave them, the pilot run of adapt_alpha="pilot"). ``progress(s, t, S, elapsed)``: called after every
    inner step with the iteration index s (from 0), the step t within it, S (None: chosen by the clock)
    and the seconds since :meth:`start`.
    """

    def __init__(self, pmc, drain: bool = True, progress=None):
        self.pmc = pmc
        self.drain = drain
        self.on_step = progress
        self.deadline = None
        self.S = None                 # outer iterations to run; None: as many as the deadline allows
        self.t = 0                    # inner steps of the current iteration
        self.iterating = False        # the first iteration has been started
        self.iter_times, self.step_times = [], []

    def start(self, deadline):
        """The pre-pass (E~, e_d) and the pilot α if not done yet, then S: settings.S, else 1 without a
        deadline, else chosen by the clock."""
        pmc, st = self.pmc, self.pmc.settings
        self.t_start = time.perf_counter()
        self.deadline = deadline
        if pmc.e_d is None:
            pmc.estimate_mean_energy()
        if st.adapt_alpha == "pilot" and "pilot_alpha" not in pmc.stats:
            pmc.run_pilot()
        self.S = st.S if st.S is not None else (None if deadline is not None else 1)
        self.iter_start = time.perf_counter()

    def step(self) -> bool:
        """One inner step of the driver, after the cuts due now: the T cap, a deadline that would fall inside
        the iteration, the iteration used up (then another one starts or the render stops: False)."""
        pmc, st = self.pmc, self.pmc.settings
        if not self.iterating:
            self.iterating = True
            pmc.start_iteration()
            self.t = 0
        if st.T is not None and self.t >= st.T:
            pmc.flush_unreached()
        if self.deadline is not None and pmc.cursor < pmc.order.size:
            if time.perf_counter() + self._drain_estimate() >= self.deadline:
                # the budget ends inside this iteration: its unreached seeds are paid (exact, like a T cap:
                # which seeds those are does not depend on their values), then drain
                pmc.flush_unreached()
                pmc.stats["deadline_flush"] = True
        if pmc.iteration_exhausted():
            if not self._another_iteration():
                return False
            pmc.start_iteration()
            self.iter_start = time.perf_counter()
            self.t = 0
        t0 = time.perf_counter()
        pmc.step()
        self.step_times.append(time.perf_counter() - t0)
        pmc.stats["iteration_steps"][-1] += 1
        self.t += 1
        if self.on_step is not None:
            self.on_step(pmc.iterations - 1, self.t, self.S, time.perf_counter() - self.t_start)
        return True

    def _drain_estimate(self) -> float:
        """Seconds a drain is expected to take: 1/q + 2 inner steps (a chain survives 1/q steps on
        average) at the median step time so far."""
        step = np.median(self.step_times) if self.step_times else 0.0
        return (1.0 / self.pmc.settings.eliminate + 2) * step

    def _another_iteration(self) -> bool:
        """The current iteration is used up: whether another one starts."""
        now = time.perf_counter()
        self.iter_times.append(now - self.iter_start)
        more = self.S is None or self.pmc.iterations < self.S
        if more and self.deadline is not None:
            # start another iteration only if a whole one is expected to fit: a cut iteration is mostly
            # paid by the flush (path-tracing noise at n_uniform spp) and, weighted like the others, made
            # the average worse (box, 30 s: Err 3-4.5 with S = 2 cut vs 1.7 with S = 1 complete)
            more = now + float(np.mean(self.iter_times)) + self._drain_estimate() < self.deadline
        return more

    def interrupt(self):
        """Ctrl-C: the current iteration's unreached seeds are paid (the image stays unbiased: docs/pmc.md)."""
        self.pmc.population.sync()
        self.pmc.flush_unreached()

    def finish(self):
        if self.drain:
            self.pmc.drain()

    def finish_interrupted(self):
        self.pmc.exact = False
        log.warning("second interrupt during the drain: the running chains' remaining deposits are "
                    "missing (the image is biased low; result.stats['exact'] = False)")

    def close(self):
        """The run's statistics: S, T, whether the image is exact (docs/pmc.md), then the driver's."""
        pmc, st = self.pmc, self.pmc.settings
        pmc.population.sync()
        pmc.stats["S"] = pmc.iterations
        pmc.stats["T"] = st.T
        # S chosen by the clock (time= without S, more than one iteration): whether another iteration
        # starts depends on how long the earlier ones took, i.e. on their seeds' energies, so the average
        # over S is consistent, not exact (docs/pmc.md); each iteration and the end of render stay exact
        by_time = self.deadline is not None and st.S is None and pmc.iterations > 1
        pmc.stats["iterations_chosen_by_time"] = by_time
        pmc.stats["exact"] = pmc.exact and st.adapt_alpha != "online" and not by_time
        pmc.stats["unbiased_end"] = pmc.exact
        pmc.finish_stats()
