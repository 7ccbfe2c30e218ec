"""benchmarks/table1.py --quick end to end (issue 10): every column and file, seeds and options recorded, and
one recorded run reproduced from the JSON; report.py and analyse_errors.py on its output; the reference
lookup (never a window reference, issue 17). The quick run (a subprocess, as a user runs it) covers every
scene in both modes with one seed and 0.2 s equal-time budgets; the slow one is the whole --quick pipeline
(2 seeds, 1.5 s budgets). The other benchmark scripts' quick forms: tests/test_benchmarks_quick.py."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _load(name):
    """benchmarks/NAME.py as a module (registered in sys.modules first, as an import does: its dataclasses
    need it)."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


ROW_KEYS = ("scene", "mode", "method", "status", "options", "runs", "curve", "err", "relmse", "caustic_err",
            "time", "eff", "eff_ratio_vs_E", "eff_ratio_vs_PT", "caustic_eff_ratio_vs_PT")
RUN_KEYS = ("seed", "scene_file", "render_kwargs", "time", "err", "relmse", "caustic_err", "eff", "image", "png",
            "stats_file", "stats", "ref_noise_ok", "ref_noise_err")
MD_COLUMNS = ("Method", "Iter (S, T)", "N_variance", "N_caustics", "Time (s)", "Err", "relMSE",
              "caustic-crop Err", "Eff", "Eff / E", "Eff / PT")


def check_output(out: Path, scenes, modes, n_seeds):
    res = json.loads((out / "table1.json").read_text())
    meta = res["meta"]
    for k in ("command", "commit", "date", "device", "seeds", "modes", "args", "quick"):
        assert k in meta, k
    assert len(meta["seeds"]) == n_seeds and meta["quick"] is True
    md = (out / "table1.md").read_text()
    header = [ln for ln in md.splitlines() if ln.startswith("| Method |")]
    assert header, md
    for col in MD_COLUMNS:
        assert f"| {col} |" in header[0], col
    for sc in scenes:
        entry = next(e for e in res["scenes"] if e["scene"] == sc)
        if entry.get("skipped"):
            assert "skipped" in md
            continue
        st = entry["settings"]
        for k in ("S", "T", "n_uniform", "n_variance", "n_caustics", "seconds", "pt_spp_equal_work", "pmc"):
            assert k in st, k
        for k in ("population", "mutations", "eliminate", "radii", "spp_estimate"):
            assert k in st["pmc"], k
        assert (out / entry["reference_exr"]).exists() and (out / entry["reference_png"]).exists()
        for mode in modes:
            rows = {r["method"]: r for r in res["rows"] if r["scene"] == sc and r["mode"] == mode}
            assert set(rows) == {"PT", "E", "+Lens", "+Reg", "+Lens+Reg", "Best"}
            assert rows["Best"]["options"].get("preset") == "best"
            for name, r in rows.items():
                for k in ROW_KEYS:
                    assert k in r, (name, k)
                assert r["status"].startswith("ok") or r["status"] == "not implemented", (name, r["status"],
                                                                                        r["message"])
                if r["status"] == "not implemented":
                    assert "not implemented" in r["message"] and not r["runs"]
                    continue
                assert [x["seed"] for x in r["runs"]] == meta["seeds"]
                for x in r["runs"]:
                    for k in RUN_KEYS:
                        assert k in x, (name, k)
                    assert x["err"] > 0 and x["time"] > 0 and x["eff"] > 0
                    assert x["render_kwargs"]["seed"] == x["seed"]
                    for f in (x["image"], x["png"], x["stats_file"]):
                        assert (out / f).exists(), f
                assert r["curve"], name
            assert rows["E"]["eff_ratio_vs_E"]["median"] == pytest.approx(1.0)
            assert rows["PT"]["eff_ratio_vs_PT"]["median"] == pytest.approx(1.0)
            assert rows["E"]["eff_ratio_vs_PT"]["n"] == n_seeds
            assert rows["+Reg"]["options"].get("n_variance") == st["n_variance"]
            assert rows["+Reg"]["options"].get("regeneration") == "variance+caustics"
            assert rows["+Lens"]["options"].get("lens") == "new"
            assert rows["+Lens+Reg"]["options"].get("n_caustics") == st["n_caustics"]
            if mode == "equal-work":
                assert rows["PT"]["options"]["spp"] == st["pmc"]["spp_estimate"] + st["S"] * st["n_uniform"]
                assert rows["E"]["options"]["S"] == st["S"]
            else:
                assert rows["PT"]["options"]["time"] == rows["E"]["options"]["time"] == st["seconds"]
    return res


def check_rerun(t1, out: Path, res, scene="cornell-box", method="E"):
    """The recorded options of an equal-work run reproduce its image (up to float summation order)."""
    import pyrender_pmc as pp
    row = next(r for r in res["rows"] if r["scene"] == scene and r["method"] == method and r["mode"] == "equal-work")
    run = row["runs"][0]
    again = t1.rerun(run)
    old = pp.read_image(out / run["image"])[..., :3]
    new = np.asarray(again.image[..., :3], np.float32)
    tol = 1e-4 * float(np.abs(old).max()) + 1e-6
    assert np.abs(new - old).max() <= tol, (np.abs(new - old).max(), tol)


def test_find_reference_never_takes_a_window_reference(tmp_path):
    """Issue 17 item 0: benchmarks/references/dragon_160_caustic_crop (a window reference: its record has the
    whole image's resolution 160x120 and 40x the spp of dragon_160) was taken for the dragon's whole-image
    reference at the quick 32x24 (then 9x7 after the box filter: "image is 32x24 but the reference is 9x7").
    The stored dragon_160 must win; a folder holding only a window reference has no whole-image reference."""
    t1 = _load("table1")
    mean, var, desc = t1.find_reference("scenes/dragon/dragon.json", (32, 24))
    assert mean.shape == var.shape == (24, 32, 3)
    assert desc["path"] == "benchmarks/references/dragon_160.npz" and desc["box_filter"] == 5
    from pyrender_pmc import reference as R
    st = R.new_state(8, 6, {"scene": "scenes/dragon/dragon.json", "resolution": [8, 6], "window": [0, 0, 4, 3]})
    st.spp = 4
    R.write_state(tmp_path / "d_crop", st, images=False)
    assert t1.find_reference("scenes/dragon/dragon.json", (8, 6), folders=[tmp_path]) is None
    R.write_state(tmp_path / "d", R.new_state(8, 6, {"scene": "scenes/dragon/dragon.json", "resolution": [8, 6]}),
                  images=False)
    mean, _, desc = t1.find_reference("scenes/dragon/dragon.json", (8, 6), folders=[tmp_path])
    assert mean.shape == (6, 8, 3) and desc["path"].endswith("d.npz") and desc["spp"] == 0


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """benchmarks/table1.py --quick as a user runs it, in a subprocess, on every scene and in both modes (one
    seed; equal time at 0.2 s): (OUT, stdout). Shared by the table1, report.py and analyse_errors.py tests."""
    out = tmp_path_factory.mktemp("table1") / "t1"
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "table1.py"), "--quick", "--mode", "both",
                        "--seeds", "1", "--seconds", "0.2", "--out", str(out)], cwd=out.parent, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out, r.stdout


def test_table1_quick_smoke(quick_run):
    """Every scene, both modes, one seed: table, JSON, files, and a rerun from the recorded options."""
    out, stdout = quick_run
    res = check_output(out, list(_load("table1").SCENES), ["equal-work", "equal-time"], 1)
    assert "pipeline test" in stdout
    assert not any(e.get("skipped") for e in res["scenes"]), [e.get("skipped") for e in res["scenes"]]
    check_rerun(_load("table1"), out, res)


def test_report_quick(quick_run, tmp_path):
    """benchmarks/report.py on the quick output: the sections, and every image it links exists."""
    import re
    out, _ = quick_run
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "report.py"), str(out)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    text = (out / "report.md").read_text()
    assert "Acceptance and success rates" in text and "β maps and seed counts" in text
    assert "| E | lens |" in text
    for sc in _load("table1").SCENES:
        assert f"## {sc}, equal-work" in text and f"## {sc}, equal-time" in text, sc
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert links and all((out / p).is_file() for p in links), [p for p in links if not (out / p).is_file()]
    if importlib.util.find_spec("matplotlib") is None:
        assert "matplotlib is not installed" in text


def test_analyse_errors_quick(quick_run, tmp_path):
    """benchmarks/analyse_errors.py on the quick output: a row per scene and method in each mode."""
    out, _ = quick_run
    for mode in ("equal-work", "equal-time"):
        r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "analyse_errors.py"), str(out), "--mode", mode],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        for sc in _load("table1").SCENES:
            part = r.stdout.split(f"## {sc}\n", 1)[1].split("## ", 1)[0]
            assert all(f"| {m} |" in part for m in _load("table1").METHODS), (mode, sc, part)


@pytest.mark.slow
def test_table1_quick_full(tmp_path):
    """The whole --quick pipeline as a user runs it (3 scenes, both modes, 2 seeds), then the report. Slow
    (135 s): the smoke test above keeps the pipeline, its files and a rerun in CI."""
    out = tmp_path / "t1"
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "table1.py"), "--quick", "--mode", "both",
                        "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    res = check_output(out, ["cornell-box", "dragon", "room"], ["equal-work", "equal-time"], 2)
    assert "pipeline test" in r.stdout
    room = next(e for e in res["scenes"] if e["scene"] == "room")
    if not room.get("skipped") and room["reference"]["kind"] != "stored":
        assert "on the fly" in room["reference"]["kind"]
    check_rerun(_load("table1"), out, res, scene="cornell-box", method="PT")
    r = subprocess.run([sys.executable, str(REPO / "benchmarks" / "report.py"), str(out)], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    text = (out / "report.md").read_text()
    if importlib.util.find_spec("matplotlib") is not None:
        assert "Err versus time" in text and (out / "report" / "cornell-box_equal-work_err_time.png").exists()
