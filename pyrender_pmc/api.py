"""The public render entry point."""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .device import get_context
from .integrators import loop
from .integrators.registry import integrator_class
from .options import METHODS, validate, validate_scene  # METHODS re-exported
from .scene.device import DeviceScene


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


def render(scene, method: str = "pt", spp: int | None = None, time: float | None = None,
           resolution=None, device=None, seed: int = 0, max_segments: int | None = None,
           rr_start: int | None = None, progress: bool = False, batch_seconds: float = 0.25,
           **method_options) -> RenderResult:
    """Render a scene with a registered method (pyrender_pmc/integrators/registry.py).

    ``scene``: a :class:`~pyrender_pmc.scene.types.Scene`, or a path / dict for :func:`load_scene`.
    ``spp`` samples per pixel (methods with an spp budget: "pt"), or ``time`` seconds (whichever is given;
    default ``options.DEFAULT_SPP`` = 16 spp). The common options are validated by
    :func:`pyrender_pmc.options.validate` (errors name the option), the method's own options
    (``**method_options``) by its integrator, both before any work; the scene by
    :func:`pyrender_pmc.options.validate_scene`.
    ``resolution`` (w, h) overrides the camera's. ``device``: see :mod:`pyrender_pmc.device`.
    ``progress``: a progress bar. Ctrl-C stops the render and returns what was rendered so far
    (``result.interrupted``); the loop: pyrender_pmc/integrators/loop.py.

    ``method="pmc-er-e"`` takes the options of :class:`~pyrender_pmc.integrators.pmc.PMCSettings`
    (population=5000, mutations=20, radii=(5, 10, 50), eliminate=0.4, S, T, spp_estimate=16,
    n_uniform=1, lens="veach", regeneration="stratified", adapt_alpha="online"|"pilot"|"off");
    ``time`` bounds its s/t loops. See docs/pmc.md.
    """
    opt = validate(method, spp=spp, time=time, resolution=resolution, seed=seed, max_segments=max_segments,
                   rr_start=rr_start, batch_seconds=batch_seconds)
    cls = integrator_class(method)
    settings = cls.settings(method_options)
    scene = _scene(scene)
    validate_scene(scene)
    t0 = _time.perf_counter()
    ctx = get_context(device)
    ds = DeviceScene(scene, ctx, resolution=opt.resolution, max_segments=opt.max_segments, rr_start=opt.rr_start)
    t_upload = _time.perf_counter() - t0
    t0 = _time.perf_counter()
    integrator = cls.create(ds, opt, settings)
    t_build = _time.perf_counter() - t0
    t0 = _time.perf_counter()
    deadline = t0 + opt.time if opt.time is not None else None
    interrupted = loop.run(integrator, deadline, progress)
    seconds = {"scene_upload_and_bvh": t_upload, "bvh": ds.bvh_seconds, "kernel_build": t_build,
               "render": _time.perf_counter() - t0}
    stats = integrator.stats()
    stats.update({"method": method, "device": ctx.info.label, "resolution": (ds.width, ds.height),
                  "seed": opt.seed})
    stats.setdefault("seconds", {}).update(seconds)
    return RenderResult(image=integrator.image(), variance=integrator.variance(), stats=stats,
                        interrupted=interrupted)


def _scene(scene):
    """A Scene as given, else loaded from a path or dict."""
    from .scene.loader import load_scene
    from .scene.types import Scene
    return scene if isinstance(scene, Scene) else load_scene(scene)
