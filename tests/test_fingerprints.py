"""No image changed (issue 17): a fixed set of configurations — PT, E and its options, lens="new", every
regeneration mode and weight option, a T cap and a time budget with a fixed iteration count — renders the
fingerprints recorded before the restructure (tests/references/fingerprints.json, written by
``python -m pyrender_pmc.testing.fingerprints --record``). A change that must alter an image re-records
them and says so in its commit and in benchmarks/RESULTS.md."""
import json
from pathlib import Path

import pytest

from pyrender_pmc.testing import fingerprints as fp

RECORDED = json.loads((Path(__file__).parent / "references" / "fingerprints.json").read_text())


@pytest.mark.parametrize("name", sorted(fp.CONFIGS))
def test_same_image_as_recorded(name):
    assert name in RECORDED, f"{name} has no recorded fingerprint"
    bad = fp.compare(fp.render_config(name), RECORDED[name])
    assert not bad, f"{name}: " + "; ".join(bad)


def test_a_changed_image_is_seen():
    """The comparison sees a one-seed difference (another image of the same configuration) and a 0.1 %
    change of one block (1e-3 of the largest block added: 5x the tolerance of the mean block)."""
    scene, kw = fp.CONFIGS["E_box"]
    import pyrender_pmc as pp
    r = pp.render(pp.load_scene(scene), **{**kw, "seed": kw["seed"] + 1})
    assert fp.compare(fp.fingerprint(r.image, r.stats), RECORDED["E_box"])
    got = json.loads(json.dumps(RECORDED["E_box"]))
    got["blocks"][2][3][1] += 1e-3 * max(abs(v) for row in got["blocks"] for px in row for v in px)
    assert fp.compare(got, RECORDED["E_box"])
