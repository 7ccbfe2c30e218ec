"""OpenCL platform/device selection.

Default: the first GPU if any, else a PoCL CPU device. When several PoCL platforms are installed
(the ``pocl-binary-distribution`` wheel and Debian's ``pocl-opencl-icd`` can both be present) the one
with the highest PoCL version is preferred, and the choice is logged. Override with the ``device``
argument, the ``PYRENDER_PMC_DEVICE`` environment variable, or the CLI's ``--device``:

* ``"P:D"``  platform index P, device index D as listed by :func:`devices`;
* ``"cpu"`` / ``"gpu"``: the preferred device of that type;
* any other string: the first device whose "platform / device" name contains it (case-insensitive).
"""
from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from functools import lru_cache

from .errors import DeviceError

log = logging.getLogger("pyrender_pmc")

ENV_DEVICE = "PYRENDER_PMC_DEVICE"


@dataclass(frozen=True)
class DeviceInfo:
    platform_index: int
    device_index: int
    platform_name: str
    platform_version: str
    name: str
    type: str  # "cpu" | "gpu" | "other"
    compute_units: int

    @property
    def id(self) -> str:
        return f"{self.platform_index}:{self.device_index}"

    @property
    def label(self) -> str:
        return f"[{self.id}] {self.platform_name} ({self.platform_version}) / {self.name} ({self.type})"

    @property
    def is_pocl(self) -> bool:
        return "pocl" in self.platform_version.lower() or "portable computing" in self.platform_name.lower()

    def pocl_version(self) -> tuple:
        m = re.search(r"pocl\s+(\d+)\.(\d+)", self.platform_version, re.I)
        return (int(m.group(1)), int(m.group(2))) if m else (0, 0)


def _cl():
    import pyopencl as cl
    return cl


@lru_cache(maxsize=None)
def _enumerate() -> tuple:
    cl = _cl()
    out = []
    try:
        platforms = cl.get_platforms()
    except cl.Error as e:  # no ICD at all
        raise DeviceError(f"no OpenCL platform found ({e}); install pocl-binary-distribution") from e
    for pi, p in enumerate(platforms):
        try:
            devs = p.get_devices()
        except cl.Error:
            continue
        for di, d in enumerate(devs):
            if d.type & cl.device_type.GPU:
                t = "gpu"
            elif d.type & cl.device_type.CPU:
                t = "cpu"
            else:
                t = "other"
            out.append(DeviceInfo(pi, di, p.name.strip(), p.version.strip(), d.name.strip(), t,
                                  int(d.max_compute_units)))
    return tuple(out)


def devices() -> list:
    """All OpenCL devices, as :class:`DeviceInfo` records (``.label`` is a printable line)."""
    return list(_enumerate())


def _preferred(cands):
    # among several PoCL platforms, the newest PoCL; otherwise enumeration order
    return sorted(cands, key=lambda d: tuple(-x for x in d.pocl_version()))[0]


def select_device(spec=None) -> DeviceInfo:
    """Resolve a device spec (see module docstring) to a :class:`DeviceInfo`."""
    devs = devices()
    if not devs:
        raise DeviceError("no OpenCL device found; install pocl-binary-distribution for a CPU device")
    source = "argument"
    if spec is None or spec == "":
        spec = os.environ.get(ENV_DEVICE) or None
        source = ENV_DEVICE
    if isinstance(spec, DeviceInfo):
        return spec
    if spec is None:
        gpus = [d for d in devs if d.type == "gpu"]
        if gpus:
            pick = gpus[0]
        else:
            cpus = [d for d in devs if d.type == "cpu" and d.is_pocl] or [d for d in devs if d.type == "cpu"] or devs
            pick = _preferred(cpus)
        pocl_platforms = {d.platform_index for d in devs if d.is_pocl}
        if len(pocl_platforms) > 1:
            log.info("pyrender_pmc: %d PoCL platforms installed; picked %s", len(pocl_platforms), pick.label)
        return pick
    s = str(spec).strip()
    m = re.fullmatch(r"(\d+):(\d+)", s)
    if m:
        for d in devs:
            if (d.platform_index, d.device_index) == (int(m.group(1)), int(m.group(2))):
                return d
    elif s.lower() in ("cpu", "gpu"):
        c = [d for d in devs if d.type == s.lower()]
        if c:
            return _preferred(c)
    else:
        c = [d for d in devs if s.lower() in f"{d.platform_name} / {d.name}".lower()]
        if c:
            return _preferred(c)
    listing = "\n  ".join(d.label for d in devs)
    raise DeviceError(f"no OpenCL device matches {s!r} (from {source}); available:\n  {listing}")


class DeviceContext:
    """An OpenCL context and in-order queue on one device, plus its program cache."""

    def __init__(self, info: DeviceInfo):
        cl = _cl()
        self.info = info
        plat = cl.get_platforms()[info.platform_index]
        self.device = plat.get_devices()[info.device_index]
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context)
        self.programs = {}  # filled by pyrender_pmc.program

    def __repr__(self):
        return f"DeviceContext({self.info.label})"


_contexts = {}


def get_context(spec=None) -> DeviceContext:
    """The (cached) :class:`DeviceContext` for a device spec."""
    info = select_device(spec)
    key = (info.platform_index, info.device_index)
    if key not in _contexts:
        _contexts[key] = DeviceContext(info)
        log.info("pyrender_pmc: using %s", info.label)
    return _contexts[key]
