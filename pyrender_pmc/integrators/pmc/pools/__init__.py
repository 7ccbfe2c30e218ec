"""Regeneration pools (the interface is in base.py)."""
from .base import DrawContext, EyeTrace, LightTrace, Pool, PoolSetup, Prepass, SeedBatch, SeedTracer, pixel_seed_batch
from .base import in_caustic_class
from .caustics import CausticsPool, CausticWeighting, caustic_weights
from .stratified import StratifiedPixelPool, stratified_positions
from .variance import VariancePixelPool, perceptual_variance, tvi


def make_pools(settings):
    """The pools of a regeneration setting, in a fixed order (the pixel pool first: it reads the tracking
    image, which only eye seeds of earlier iterations have written)."""
    r = settings.regeneration
    pools = []
    if r in ("stratified", "caustics"):
        pools.append(StratifiedPixelPool(settings.n_uniform))
    if r in ("variance", "variance+caustics"):
        pools.append(VariancePixelPool(settings.n_uniform, settings.n_variance, settings.display_scale,
                                       settings.variance_cap))
    if r in ("caustics", "variance+caustics"):
        pools.append(CausticsPool(settings.n_uniform, settings.n_caustics, settings.caustic_weights))
    return pools


__all__ = ["Pool", "SeedBatch", "DrawContext", "SeedTracer", "EyeTrace", "LightTrace", "PoolSetup", "Prepass",
           "pixel_seed_batch", "StratifiedPixelPool", "stratified_positions", "VariancePixelPool",
           "perceptual_variance", "tvi", "CausticsPool", "CausticWeighting", "caustic_weights", "in_caustic_class",
           "make_pools"]
