"""Named pmc-er-e configurations (``preset=...``, CLI ``--preset``): a preset supplies option values, and
every option given explicitly wins over it. ``"paper"`` is the paper's configuration (the dataclass
defaults: Veach's perturbations, stratified regeneration, every path redistributed except E S* L);
``"best"`` is the most efficient unbiased configuration measured on this project's scenes at equal time
(benchmarks/search_preset.py; the figures, machine and command are in benchmarks/RESULTS.md, section
"preset best"). Every preset is unbiased: presets only choose among the options, each of which is.
"""
from __future__ import annotations

PRESETS = {
    "paper": {},
    # benchmarks/search_preset.py, 30 s equal time, 2 seeds (RESULTS.md "preset best"): on the Cornell box
    # 1.3x path tracing's efficiency (2.4-3x in the caustic crop), the only configuration found that beats
    # it there; E D L to the path tracer's NEE (it took half of the mutations), the new lens perturbation,
    # and 4 positions per pixel per iteration so that several iterations complete in the budget. On the
    # glass dragon NO configuration tried beats path tracing (this one: 0.02x; the least bad, E with
    # n_uniform=4: 0.09x): rare bright seeds that chains cannot spread dominate the error there.
    "best": {"lens": "new", "pt_classes": ("emitter", "direct"), "n_uniform": 4},
}
PRESET_NAMES = tuple(PRESETS)


def preset_options(name: str) -> dict:
    from ...errors import PyrenderPMCError
    if name not in PRESETS:
        raise PyrenderPMCError(f"pmc-er-e option preset: unknown preset {name!r} (known: {', '.join(PRESET_NAMES)})")
    return dict(PRESETS[name])
