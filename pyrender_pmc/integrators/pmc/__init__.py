"""PMC-ER-E (``method="pmc-er-e"``): settings, population, pre-pass, perturbations, elimination, pools and
the driver. docs/pmc.md has the design and the unbiasedness argument."""
from .driver import PMCERE
from .population import Population
from .settings import PMCSettings

__all__ = ["PMCERE", "PMCSettings", "Population"]
