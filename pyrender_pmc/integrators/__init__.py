"""The rendering methods. base.py: the integrator protocol; registry.py: the methods by name (``method=``);
loop.py: the one render loop (time budget, progress bar, Ctrl-C); path.py: ``pt``; pmc/: ``pmc-er-e``."""
