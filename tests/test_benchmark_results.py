"""The benchmark results in the repository are reproducible from it (issue 17 item 9): every link of every
committed Markdown file under benchmarks/results resolves to a committed file, and the committed report is
exactly what its one command (stated in its header) makes from the committed JSON."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from test_table1 import _load

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def committed_files() -> set:
    try:
        r = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, timeout=60)
    except OSError as e:
        pytest.skip(f"git is not available ({e}): cannot list the committed files")
    if r.returncode != 0:
        pytest.skip(f"not a git checkout ({r.stderr.strip()}): cannot list the committed files")
    return {f for f in r.stdout.split("\0") if f}


def test_every_link_of_a_committed_result_resolves_to_a_committed_file():
    files = committed_files()
    mds = sorted(f for f in files if f.startswith("benchmarks/results/") and f.endswith(".md"))
    assert "benchmarks/results/report_30s/report.md" in mds
    broken = []
    for md in mds:
        for target in LINK.findall((REPO / md).read_text()):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue                                   # a URL or an anchor
            path = (REPO / md).parent / target.split("#", 1)[0]
            rel = str(path.resolve().relative_to(REPO.resolve())) if path.resolve().is_relative_to(REPO.resolve()) \
                else str(path)
            if rel not in files:
                broken.append((md, target))
    assert not broken, broken


def test_committed_report_regenerates_from_the_committed_json(tmp_path):
    """report_30s/report.md == what `report.py RESULT.json --out report_30s --no-figures` writes (made here in
    a copy of benchmarks/results, so only the folder names in its header differ)."""
    committed = (RESULTS / "report_30s" / "report.md").read_text()
    m = re.search(r"Made by `python benchmarks/report.py (\S+) --out (\S+) --no-figures`", committed)
    assert m, "the committed report states the command that makes it"
    src, dest = (REPO / m.group(1)), (REPO / m.group(2))
    copy = tmp_path / "results"
    copy.mkdir()
    for f in (src, src.with_suffix(".md")):
        shutil.copy(f, copy / f.name)
    rep = _load("report")
    made = rep.report(copy / src.name, copy / dest.name, figures=False).read_text()
    assert made.replace(str(copy), str(RESULTS.relative_to(REPO))) == committed
