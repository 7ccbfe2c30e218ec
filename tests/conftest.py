"""Shared fixtures: one OpenCL context per available device (PoCL CPU always; GPU when present)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_MESHES = SHARED / "scenes" / "meshes"


def _device_specs():
    try:
        from pyrender_pmc.device import devices
        devs = devices()
    except Exception:
        return []
    return [d.id for d in devs]


@pytest.fixture(scope="session")
def ctx():
    """The default device's context (what users get)."""
    from pyrender_pmc.device import get_context
    try:
        return get_context()
    except Exception as e:  # pragma: no cover - no OpenCL at all
        pytest.skip(f"no OpenCL device: {e}")


@pytest.fixture(scope="session", params=_device_specs() or ["none"])
def each_ctx(request):
    """Every OpenCL device present, once each (absent kinds are simply not parametrised)."""
    if request.param == "none":
        pytest.skip("no OpenCL device")
    from pyrender_pmc.device import get_context
    return get_context(request.param)


@pytest.fixture(scope="session")
def mitsuba_variant():
    """The Mitsuba variant the peer tests use, chosen without risking this process: every candidate is
    first probed by a tiny render in a subprocess (pyrender_pmc.interop.mitsuba.choose_variant; the
    verdict is cached). PYRENDER_PMC_MITSUBA_VARIANT forces one. Skips, with the probes' reasons, when
    mitsuba is missing or no variant can render."""
    pytest.importorskip("mitsuba")
    from pyrender_pmc.interop import mitsuba as pm
    v, why = pm.choose_variant()
    if v is None:
        pytest.skip(why)
    pm.set_variant(v)
    return v


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def cbox_path():
    return REPO / "scenes" / "cornell-box" / "cornell-box.json"


def pytest_report_header(config):
    try:
        from pyrender_pmc.device import devices, select_device
        return [f"pyrender_pmc devices: {[d.label for d in devices()]}", f"default: {select_device().label}"]
    except Exception as e:
        return [f"pyrender_pmc: no OpenCL ({e})"]


def pytest_collection_modifyitems(config, items):
    """How pytest-xdist spreads the default run over its workers (setup.cfg: ``-n 2 --dist loadgroup``): a
    module's tests stay on one worker, so its module- and session-scoped fixtures (the peer renders, the
    probe seeds, the agreement runs' cache of pyrender_pmc.testing.agreement) are computed once — except
    tests/test_agreement_cv.py, whose box and dragon runs share nothing and form two groups (the largest
    two: they start first, one per worker). Without xdist the marks do nothing."""
    for item in items:
        group = item.module.__name__
        if group == "test_agreement_cv":
            group += "[dragon]" if "dragon" in item.nodeid else "[box]"
        item.add_marker(pytest.mark.xdist_group(group))
