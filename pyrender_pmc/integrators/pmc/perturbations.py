"""Which perturbations run: settings -> the `enabled` mask of pmc_mutate (kernels/pmc/perturbations.h).

A perturbation is a kernel header kernels/pmc/perturb_<name>.h behind the interface documented in
kernels/pmc/perturbations.h, and one PERTURB_* bit in kernels/pmc/constants.h; its name here maps the
setting to the bit and names its statistics.
"""
from __future__ import annotations

from . import constants as K

NAMES = {K.PERTURB_LENS_VEACH: "lens", K.PERTURB_CAUSTIC_VEACH: "caustic", K.PERTURB_LENS_NEW: "lens_new",
         K.PERTURB_NONE: "not_perturbable"}


def enabled_mask(settings) -> int:
    if settings.lens == "new":
        return K.PERTURB_LENS_NEW  # the new lens perturbation alone moves every path form
    m = 0
    if "lens" in settings.perturbations:
        m |= K.PERTURB_LENS_VEACH
    if "caustic" in settings.perturbations:
        m |= K.PERTURB_CAUSTIC_VEACH
    return m


def active_names(settings):
    m = enabled_mask(settings)
    return [NAMES[b] for b in (K.PERTURB_LENS_VEACH, K.PERTURB_CAUSTIC_VEACH, K.PERTURB_LENS_NEW) if m & b]
