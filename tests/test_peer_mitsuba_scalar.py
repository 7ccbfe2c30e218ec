"""The peer tests once more on Mitsuba's ``scalar_rgb`` (issue 11), besides the default run.

The default run uses the first variant that renders (``llvm_ad_rgb`` where libLLVM 19 is installed).
This test re-runs ``test_peer_mitsuba.py`` and ``test_peer_mitsuba_scenes.py`` in a subprocess with
``PYRENDER_PMC_MITSUBA_VARIANT=scalar_rgb`` (the "small" budget, ~3.5 min on 2 cores) and checks from the
junit report that they passed and really ran on scalar_rgb. Where the default variant already is
scalar_rgb (a machine without libLLVM 19, like CI's) the default run has covered it and this test skips,
unless ``PYRENDER_PMC_PEER_SCALAR_RERUN=always``.
"""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = [pytest.mark.peer, pytest.mark.statistical]

REPO = Path(__file__).resolve().parents[1]


def test_peer_tests_pass_on_scalar_rgb(mitsuba_variant, tmp_path):
    if mitsuba_variant == "scalar_rgb" and os.environ.get("PYRENDER_PMC_PEER_SCALAR_RERUN") != "always":
        pytest.skip("the default peer run already used scalar_rgb")
    report = tmp_path / "junit.xml"
    env = dict(os.environ, PYRENDER_PMC_MITSUBA_VARIANT="scalar_rgb")
    env.pop("PYRENDER_PMC_PEER_BUDGET", None)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
                        "-o", "junit_family=xunit1",
                        "tests/test_peer_mitsuba.py", "tests/test_peer_mitsuba_scenes.py"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=1200)
    tail = (p.stdout + p.stderr)[-4000:]
    assert p.returncode == 0, tail
    cases = ET.parse(report).getroot().iter("testcase")
    ran = skipped = 0
    for c in cases:
        if c.find("skipped") is not None:
            skipped += 1
            continue
        ran += 1
        props = {q.get("name"): q.get("value") for q in c.iter("property")}
        assert props.get("mitsuba_variant") == "scalar_rgb", (c.get("name"), props)
        assert props.get("peer_budget") == "small", (c.get("name"), props)
    assert ran >= 10, f"only {ran} peer tests ran ({skipped} skipped)\n{tail}"
