"""The public render entry point."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from .device import get_context
from .errors import PyrenderPMCError, RenderInterrupted
from .options import METHODS  # noqa: F401  (re-exported)
from .scene.device import DeviceScene

log = logging.getLogger("pyrender_pmc")



@dataclass
class RenderResult:
    image: np.ndarray          # HxWx3 float32, linear RGB (mean radiance per pixel)
    variance: np.ndarray       # HxWx3 float32, variance of the per-pixel mean (from the second moment);
                               # NaN for pmc-er-e, whose deposits are correlated across pixels (estimate
                               # its variance from independent seeds)
    stats: dict = field(default_factory=dict)
    interrupted: bool = False

    def save(self, path, exposure: float = 0.0):
        """Write ``image`` to ``path`` (.exr linear or .png sRGB)."""
        from .imageio import write_image
        return write_image(path, self.image, exposure=exposure)


def _progress(total_spp, time_budget, show):
    if not show:
        return None
    from tqdm import tqdm
    if time_budget is not None:
        return tqdm(total=round(float(time_budget), 1), unit="s", desc="render",
                    bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}{postfix}]")
    return tqdm(total=total_spp, unit="spp", desc="render")


def render(scene, method: str = "pt", spp: int | None = None, time: float | None = None,
           resolution=None, device=None, seed: int = 0, max_segments: int | None = None,
           rr_start: int | None = None, progress: bool = False, batch_seconds: float = 0.25,
           **pmc_options) -> RenderResult:
    """Render a scene.

    ``scene``: a :class:`~pyrender_pmc.scene.types.Scene`, or a path / dict for :func:`load_scene`.
    ``spp`` samples per pixel, or ``time`` seconds (whichever is given; default 16 spp). The common
    options are validated by :func:`pyrender_pmc.options.validate` (errors name the option), the scene by
    :func:`pyrender_pmc.options.validate_scene`.
    ``resolution`` (w, h) overrides the camera's. ``device``: see :mod:`pyrender_pmc.device`.
    Ctrl-C stops the render and returns what was rendered so far (``result.interrupted``).

    ``method="pmc-er-e"`` takes the options of :class:`~pyrender_pmc.integrators.pmc.PMCSettings`
    (population=5000, mutations=20, radii=(5, 10, 50), eliminate=0.4, S, T, spp_estimate=16,
    n_uniform=1, lens="veach", regeneration="stratified", adapt_alpha="online"|"pilot"|"off");
    ``time`` bounds its s/t loops. See docs/pmc.md.
    """
    import time as _time
    from .scene.loader import load_scene
    from .scene.types import Scene
    from .integrators.path import PathTracer

    from .options import validate, validate_scene
    opt = validate(method, spp=spp, time=time, resolution=resolution, seed=seed, max_segments=max_segments,
                   rr_start=rr_start, batch_seconds=batch_seconds)
    spp, time, resolution, seed = opt.spp, opt.time, opt.resolution, opt.seed
    max_segments, rr_start, batch_seconds = opt.max_segments, opt.rr_start, opt.batch_seconds
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    validate_scene(scene)
    if method == "pmc-er-e":
        return _render_pmc(scene, time, resolution, device, seed, max_segments, rr_start, progress, pmc_options)
    if pmc_options:
        raise PyrenderPMCError(f"unknown option(s) for method 'pt': {', '.join(sorted(pmc_options))}")
    t_setup = _time.perf_counter()
    ctx = get_context(device)
    ds = DeviceScene(scene, ctx, resolution=resolution, max_segments=max_segments, rr_start=rr_start)
    t_upload = _time.perf_counter() - t_setup
    t0 = _time.perf_counter()
    pt = PathTracer(ds, seed=seed)
    t_build = _time.perf_counter() - t0
    bar = _progress(spp, time, progress)
    interrupted = False
    n_pix = ds.width * ds.height
    t_start = _time.perf_counter()
    batch = 1
    try:
        while True:
            if spp is not None:
                remaining = int(spp) - pt.samples_per_pixel
                if remaining <= 0:
                    break
                k = min(batch, remaining)
            else:
                left = float(time) - (_time.perf_counter() - t_start)
                if left <= 0 and pt.samples_per_pixel > 0:
                    break
                k = batch
            dt = pt.run(k)
            # aim each launch at ~batch_seconds so progress and Ctrl-C stay responsive
            per = dt / k
            batch = max(1, min(int(batch_seconds / max(per, 1e-9)), 4 * batch))
            if spp is None:
                left = float(time) - (_time.perf_counter() - t_start)
                batch = max(1, min(batch, int(left / max(per, 1e-9)) if left > 0 else 1))
            if bar is not None:
                elapsed = _time.perf_counter() - t_start
                rate = pt.samples_per_pixel * n_pix / max(elapsed, 1e-9)
                bar.set_postfix_str(f"{rate / 1e6:.2f} Msamples/s, {pt.samples_per_pixel} spp", refresh=False)
                if spp is not None:
                    bar.update(k)
                else:
                    bar.n = min(round(elapsed, 1), bar.total)
                    bar.refresh()
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: keeping %d spp", pt.samples_per_pixel)
    finally:
        if bar is not None:
            bar.close()
    render_seconds = _time.perf_counter() - t_start
    if pt.samples_per_pixel == 0:
        raise RenderInterrupted("interrupted before the first sample: no image")
    mean, var, nonfinite, rays = pt.read()
    if nonfinite:
        log.warning("%d samples were not finite (NaN/inf) and were dropped as zero", nonfinite)
    samples = pt.samples_per_pixel * n_pix
    stats = {
        "method": method,
        "device": ctx.info.label,
        "resolution": (ds.width, ds.height),
        "spp": pt.samples_per_pixel,
        "samples": samples,
        "rays": rays,
        "nonfinite_samples": nonfinite,
        "seconds": {"scene_upload_and_bvh": t_upload, "bvh": ds.bvh_seconds, "kernel_build": t_build,
                    "render": render_seconds, "kernels": pt.seconds},
        "samples_per_second": samples / max(pt.seconds, 1e-12),
        "rays_per_second": rays / max(pt.seconds, 1e-12),
        "seed": seed,
    }
    return RenderResult(image=mean, variance=var, stats=stats, interrupted=interrupted)


def _render_pmc(scene, time_budget, resolution, device, seed, max_segments, rr_start, progress, options):
    import time as _time
    from .integrators.pmc import PMCERE, PMCSettings
    settings = PMCSettings.from_options(options)
    if time_budget is not None:
        time_budget = float(time_budget)  # checked by options.validate in render()
    t_setup = _time.perf_counter()
    ctx = get_context(device)
    ds = DeviceScene(scene, ctx, resolution=resolution, max_segments=max_segments, rr_start=rr_start)
    t_upload = _time.perf_counter() - t_setup
    t0 = _time.perf_counter()
    pmc = PMCERE(ds, settings, seed=seed)
    t_build = _time.perf_counter() - t0
    bar = cb = None
    if progress:
        from tqdm import tqdm
        if time_budget is not None:
            bar = tqdm(total=round(time_budget, 1), unit="s", desc="pmc-er-e",
                       bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}{postfix}]")
        else:
            bar = tqdm(total=None, unit="step", desc="pmc-er-e")

        def cb(s, t, S, elapsed):
            rate = pmc.stats["mutations_tried"] / max(elapsed, 1e-9)
            bar.set_postfix_str(f"s={s + 1}{'/' + str(S) if S else ''} t={t}, {rate / 1e6:.2f} Mmut/s, "
                                f"alpha={np.round(pmc.alpha, 2).tolist()}", refresh=False)
            if time_budget is not None:
                bar.n = min(round(elapsed, 1), bar.total)
                bar.refresh()
            else:
                bar.update(1)
    t_start = _time.perf_counter()
    deadline = t_start + time_budget if time_budget is not None else None
    try:
        interrupted = pmc.run(progress=cb, deadline=deadline)
    finally:
        if bar is not None:
            bar.close()
    seconds = _time.perf_counter() - t_start
    img = pmc.image()
    st = pmc.stats
    st.update({"method": "pmc-er-e", "device": ctx.info.label, "resolution": (ds.width, ds.height), "seed": seed,
               "rays": pmc.rays(), "settings": settings.as_dict()})
    st["seconds"].update({"scene_upload_and_bvh": t_upload, "bvh": ds.bvh_seconds, "kernel_build": t_build,
                          "render": seconds})
    st["mutations_per_second"] = st["mutations_tried"] / max(st["seconds"].get("mutation", 0.0), 1e-12)
    return RenderResult(image=img, variance=np.full_like(img, np.nan), stats=st, interrupted=interrupted)
