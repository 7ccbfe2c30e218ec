"""Named pmc-er-e configurations (``preset=...``, CLI ``--preset``): a preset supplies option values, and
every option given explicitly wins over it. ``"default"`` is the dataclass defaults; ``"paper"`` the
paper's E as far as it specifies it: every path redistributed (``pt_classes=()``), the rest the defaults
(Veach's perturbations, stratified regeneration);
``"best"`` is the most efficient unbiased configuration measured on this project's three scenes at equal
time (benchmarks/search_preset.py and benchmarks/table1.py; the figures, machine and commands are in
benchmarks/RESULTS.md, section "preset best"). Every preset is unbiased: presets only choose among the options, each of which is.
"""
from __future__ import annotations

PRESETS = {
    "default": {},
    "paper": {"pt_classes": ()},
    # The configuration with the highest geometric mean of Eff/PT over box, dragon and room at 30 s equal
    # time (benchmarks/RESULTS.md, "preset best"): today's defaults, pinned here so that a later change
    # of a default does not silently change what "best" means. Measured (3-4 seeds): Eff/PT 1.13 box,
    # 2.52 room, 0.072 dragon (geometric mean 0.59); lens="new" 1.40 / 2.04 / 0.053 (0.53: better on the
    # box only); E D L to the path tracer (pt_classes + "direct") lost on every scene at n_uniform 16/2,
    # and n_uniform 4 with it (the first pick of a 2-seed box search) 0.96 / 1.61 / 0.046. No
    # configuration tried beats path tracing on the glass dragon.
    # r_mode / variance_cap act only when regeneration pools are added (their sizes depend on the image, so
    # the preset cannot give them): measured best for +Reg (RESULTS.md "+Reg weight options"), and since
    # 2026-12-17 also the defaults; pinned here for the same reason as the rest.
    "best": {"lens": "veach", "perturbations": ("lens", "caustic"), "regeneration": "stratified",
             "pt_classes": ("emitter",), "elimination": "schedule", "r_mode": "count", "variance_cap": 4},
}
PRESET_NAMES = tuple(PRESETS)


def preset_options(name: str) -> dict:
    from ...errors import PyrenderPMCError
    if name not in PRESETS:
        raise PyrenderPMCError(f"pmc-er-e option preset: unknown preset {name!r} (known: {', '.join(PRESET_NAMES)})")
    return dict(PRESETS[name])
