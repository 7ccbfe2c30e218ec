"""Regeneration pools (the interface is in base.py)."""
from .base import Pool, SeedBatch, pixel_seed_batch
from .stratified import StratifiedPixelPool, stratified_positions


def make_pools(settings):
    """The pools of a regeneration setting, in a fixed order."""
    if settings.regeneration == "stratified":
        return [StratifiedPixelPool(settings.n_uniform)]
    from ....errors import PyrenderPMCError
    raise PyrenderPMCError(f"regeneration={settings.regeneration!r} is not implemented yet "
                           "(available: 'stratified')")


__all__ = ["Pool", "SeedBatch", "pixel_seed_batch", "StratifiedPixelPool", "stratified_positions", "make_pools"]
