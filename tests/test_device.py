"""Device selection, program building/caching, build-error reporting, struct layout self-test."""

import numpy as np
import pytest

from pyrender_pmc import device as dev
from pyrender_pmc.errors import DeviceError, KernelBuildError
from pyrender_pmc.layout import check_layout, header_layout_lists, DTYPES
from pyrender_pmc.program import get_program


def test_devices_listed_and_default_is_gpu_or_pocl_cpu():
    devs = dev.devices()
    assert devs, "PoCL's CPU device should always be present"
    d = dev.select_device()
    gpus = [x for x in devs if x.type == "gpu"]
    if gpus:
        assert d.type == "gpu"
    else:
        assert d.type == "cpu" and d.is_pocl


def test_device_spec_forms(monkeypatch):
    d = dev.select_device()
    assert dev.select_device(d.id) == d
    assert dev.select_device(d.type) .type == d.type
    assert dev.select_device(d.name[:6].lower()).name.lower().startswith(d.name[:6].lower())
    monkeypatch.setenv(dev.ENV_DEVICE, d.id)
    assert dev.select_device() == d
    with pytest.raises(DeviceError, match="no OpenCL device matches 'nonexistent-xyz'"):
        dev.select_device("nonexistent-xyz")
    with pytest.raises(DeviceError, match="available"):
        dev.select_device("97:3")


def test_two_pocl_platforms_prefer_newest():
    a = dev.DeviceInfo(0, 0, "Portable Computing Language", "OpenCL 3.0 PoCL 3.0-rc2", "cpu0", "cpu", 2)
    b = dev.DeviceInfo(1, 0, "Portable Computing Language", "OpenCL 3.0 PoCL 3.1+debian", "cpu0", "cpu", 2)
    assert dev._preferred([a, b]) == b
    assert dev._preferred([b, a]) == b


def test_layout_self_test(each_ctx):
    check_layout(each_ctx)


def test_layout_lists_cover_every_dtype():
    structs, fields = header_layout_lists()
    assert set(structs) <= set(DTYPES)
    assert ("Material", "albedo") in fields


def test_layout_check_detects_mismatch(ctx, monkeypatch):
    import pyrender_pmc.layout as L
    bad = np.dtype([("type", np.int32), ("ior", np.float32), ("flags", np.int32), ("alpha", np.float32),
                    ("albedo", (np.float32, 4)), ("eta", (np.float32, 4)), ("k", (np.float32, 4))])
    monkeypatch.setitem(L.DTYPES, "Material", bad)
    with pytest.raises(AssertionError, match=r"offsetof\(Material, ior\) = 8 on device, numpy 4"):
        check_layout(ctx)


def test_program_cached(ctx):
    a = get_program(ctx, "testing/layout.cl")
    b = get_program(ctx, "testing/layout.cl")
    assert a is b
    assert a.kernel("layout_probe") is a.kernel("layout_probe")


def test_build_error_names_file_and_line(ctx, tmp_path):
    src = tmp_path / "broken.cl"
    src.write_text("#include \"common/math.h\"\n__kernel void k(__global float *x) {\n    x[0] = undefined_thing;\n}\n")
    with pytest.raises(KernelBuildError) as ei:
        get_program(ctx, str(src))
    e = ei.value
    assert str(src) in str(e)
    assert e.line == 3
    assert "undefined_thing" in str(e)
    assert f"{src}:3:" in str(e)


def test_build_error_in_included_header(ctx, tmp_path):
    (tmp_path / "bad.h").write_text("inline float f(void) {\n  return nope;\n}\n")
    src = tmp_path / "main.cl"
    src.write_text('#include "bad.h"\n__kernel void k(__global float *x) { x[0] = f(); }\n')
    with pytest.raises(KernelBuildError) as ei:
        get_program(ctx, str(src))
    assert ei.value.line == 2 and ei.value.file.endswith("bad.h")


def test_missing_kernel_file(ctx):
    with pytest.raises(KernelBuildError, match="kernel source not found"):
        get_program(ctx, "no/such/file.cl")
