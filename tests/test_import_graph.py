"""The package has no import circle (issue 17): pyrender_pmc.testing.import_graph over every module."""
from pyrender_pmc.testing import import_graph as ig


def test_no_import_cycle():
    found = ig.cycles(ig.graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_a_cycle_is_seen(tmp_path):
    """Planted: a two-module package importing each other (one at module level, one inside a function)."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from .a import g\n")
    (pkg / "c.py").write_text("from .a import b\n")
    assert ig.cycles(ig.graph(pkg)) == [["pkg.a", "pkg.b"]]
