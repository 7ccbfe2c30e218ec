"""The one warning of an import: every feature of the file that was not imported exactly.

The pbrt and glTF importers collect their notes while parsing (each once, with a count) and list them
in ONE UserWarning, which is also the Scene's ``warnings[0]``; nothing is dropped silently.
"""
from __future__ import annotations

import warnings


def import_warnings(label: str, importer: str, lines: list, stacklevel: int) -> list:
    """Warn once with ``lines`` (one per unsupported or approximated feature) and return the message as
    the Scene's ``warnings`` (``[]`` when there is nothing to say). ``stacklevel`` as for
    ``warnings.warn``, counted from the caller of this function."""
    if not lines:
        return []
    msg = (f"{label}: {importer} import: {len(lines)} unsupported or approximated "
           f"feature{'s' if len(lines) != 1 else ''}:\n" + "\n".join(lines))
    warnings.warn(msg, UserWarning, stacklevel=stacklevel + 1)
    return [msg]
