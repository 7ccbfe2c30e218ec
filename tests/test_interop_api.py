"""The documented interop API (issue 11): importable from pyrender_pmc.interop, without importing
mitsuba or trimesh at package import time."""
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_interop_names_without_importing_mitsuba():
    code = ("import sys\n"
            "import pyrender_pmc, pyrender_pmc.interop as io\n"
            "from pyrender_pmc.interop import to_mitsuba_dict, load_pbrt, load_gltf, choose_mitsuba_variant\n"
            "from pyrender_pmc.interop.mitsuba import to_mitsuba_dict as t2\n"
            "from pyrender_pmc.interop.pbrt import load_pbrt as l2\n"
            "assert to_mitsuba_dict is t2 and load_pbrt is l2\n"
            "assert 'mitsuba' not in sys.modules and 'drjit' not in sys.modules, 'mitsuba imported'\n"
            "assert sorted(io.__all__) == ['choose_mitsuba_variant', 'load_gltf', 'load_pbrt', 'to_mitsuba_dict']\n"
            "print('ok')\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert p.returncode == 0 and "ok" in p.stdout, p.stdout + p.stderr


def test_unknown_name_is_an_attribute_error():
    import pytest
    import pyrender_pmc.interop as io
    with pytest.raises(AttributeError, match="no attribute 'load_fbx'"):
        io.load_fbx
