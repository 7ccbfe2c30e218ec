"""Scene format and loader (pure Python, no OpenCL)."""
from __future__ import annotations

import copy
import json
import math
import os
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from pyrender_pmc.errors import SceneError
from pyrender_pmc.scene.loader import load_scene, CONDUCTOR_PRESETS
from pyrender_pmc.scene.types import (MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_MIRROR,
                                      MAT_NULL_BSDF)

REPO = Path(__file__).resolve().parents[1]
CORNELL = REPO / "scenes" / "cornell-box" / "cornell-box.json"
DRAGON = REPO / "scenes" / "dragon" / "dragon.json"
DRAGON_MESH = REPO.parent / "shared" / "scenes" / "meshes" / "stanford_dragon_100k.ply"

LIGHT = {"type": "quad", "material": "black", "emission": [10, 10, 10], "name": "light",
         "vertices": [[0, 2, 0], [1, 2, 0], [1, 2, 1], [0, 2, 1]]}


def base_scene(**extra):
    d = {
        "camera": {"origin": [0, 1, -5], "target": [0, 1, 0], "up": [0, 1, 0], "fov": 40,
                   "resolution": [16, 12]},
        "materials": {"white": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.5]},
                      "black": {"type": "null"},
                      "glass": {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}},
        "shapes": [
            {"type": "quad", "material": "white", "name": "floor",
             "vertices": [[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]]},
            copy.deepcopy(LIGHT),
        ],
    }
    d.update(extra)
    return d


def geo_normals(positions):
    p = np.asarray(positions, np.float64)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def shape_tris(scene, name):
    for s in scene.shapes:
        if s.name == name:
            return scene.positions[s.first_triangle:s.first_triangle + s.n_triangles]
    raise KeyError(name)


def write_obj(path, verts, faces, normals=None):
    lines = [f"v {x} {y} {z}" for x, y, z in verts]
    if normals is not None:
        lines += [f"vn {x} {y} {z}" for x, y, z in normals]
        lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in faces]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    Path(path).write_text("\n".join(lines) + "\n")


def raises(d, *fragments, path=None):
    with pytest.raises(SceneError) as ei:
        load_scene(d if path is None else path)
    msg = str(ei.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return ei.value


# ------------------------------------------------------------------------------------ the basics

def test_minimal_scene():
    s = load_scene(base_scene())
    assert s.n_triangles == 4 and s.n_spheres == 0
    assert s.positions.dtype == np.float32 and s.positions.shape == (4, 3, 3)
    assert s.normals.shape == (4, 3, 3) and not s.normals.any()
    assert s.uvs.shape == (4, 3, 2)
    assert s.tri_material.dtype == np.int32 and s.tri_emission.dtype == np.float32
    assert s.tri_material.tolist() == [0, 0, 1, 1]
    assert s.tri_emission[2:].tolist() == [[10, 10, 10]] * 2 and not s.tri_emission[:2].any()
    assert s.camera.width == 16 and s.camera.height == 12 and s.camera.fov == 40
    assert s.max_segments == 32 and s.rr_start == 5
    assert s.source is None and s.warnings == []
    assert [i.name for i in s.shapes] == ["floor", "light"]
    assert s.shapes[1].emitter and not s.shapes[0].emitter


def test_quad_is_two_triangles_in_order():
    s = load_scene(base_scene())
    v = np.array([[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]], np.float32)
    np.testing.assert_array_equal(s.positions[0], v[[0, 1, 2]])
    np.testing.assert_array_equal(s.positions[1], v[[0, 2, 3]])
    np.testing.assert_allclose(geo_normals(s.positions[:2]), [[0, 1, 0]] * 2)


def test_materials():
    d = base_scene()
    d["materials"].update({
        "m": {"type": "mirror"},
        "m2": {"type": "mirror", "reflectance": 0.9},
        "au": {"type": "conductor", "material": "Au", "roughness": 0.3},
        "cu": {"type": "conductor", "eta": [0.2, 0.9, 1.1], "k": [3.9, 2.4, 2.1], "alpha": 0.05},
        "water": {"type": "dielectric", "int_ior": "water", "ext_ior": 1.0},
        "inv": {"type": "dielectric", "int_ior": 1.0, "ext_ior": 1.5, "tint": [0.9, 1, 1]},
    })
    s = load_scene(d)
    m = {x.name: x for x in s.materials}
    assert m["white"].type == MAT_DIFFUSE and m["white"].albedo == (0.5, 0.5, 0.5) and not m["white"].specular
    assert m["black"].type == MAT_NULL_BSDF and m["black"].albedo == (0, 0, 0) and not m["black"].specular
    assert m["glass"].type == MAT_DIELECTRIC and m["glass"].ior == pytest.approx(1.5) and m["glass"].specular
    assert m["glass"].albedo == (1, 1, 1)
    assert m["inv"].ior == pytest.approx(1 / 1.5) and m["inv"].albedo == (0.9, 1, 1)
    assert m["water"].ior == pytest.approx(1.333)
    assert m["m"].type == MAT_MIRROR and m["m"].albedo == (1, 1, 1) and m["m"].specular
    assert m["m2"].albedo == (0.9, 0.9, 0.9)
    assert m["au"].type == MAT_CONDUCTOR and not m["au"].specular
    assert m["au"].alpha == pytest.approx(0.09)
    assert m["au"].eta == CONDUCTOR_PRESETS["Au"][0] and m["au"].k == CONDUCTOR_PRESETS["Au"][1]
    assert m["cu"].alpha == pytest.approx(0.05) and m["cu"].eta == (0.2, 0.9, 1.1)
    assert s.material_index("glass") == 2


def test_integrator_and_camera_defaults():
    d = base_scene(integrator={"max_segments": 8, "rr_start": 3})
    del d["camera"]["up"]
    s = load_scene(d)
    assert (s.max_segments, s.rr_start) == (8, 3)
    np.testing.assert_array_equal(s.camera.up, [0, 1, 0])


def test_camera_inside_geometry_is_fine():
    d = base_scene()
    d["shapes"].append({"type": "box", "min": [-10, -10, -10], "max": [10, 10, 10], "material": "white"})
    load_scene(d)


# ----------------------------------------------------------------------------------- bad inputs

def _mut(fn):
    d = base_scene()
    fn(d)
    return d


BAD = [
    ("unknown material name",
     lambda d: d["shapes"][0].update(material="glas"),
     ["<dict>", "field 'shapes[0].material'", "unknown material 'glas' (known: white, black, glass)"]),
    ("unknown material type",
     lambda d: d["materials"].update(x={"type": "plastic"}),
     ["<dict>", "field 'materials.x.type'", "unknown material type 'plastic'"]),
    ("unknown top-level field",
     lambda d: d.update(camrea={}),
     ["<dict>", "field 'camrea'", "unknown field 'camrea'", "did you mean 'camera'"]),
    ("unknown camera field",
     lambda d: d["camera"].update(fvo=40),
     ["field 'camera.fvo'", "unknown field"]),
    ("unknown shape field",
     lambda d: d["shapes"][0].update(emision=[1, 1, 1]),
     ["field 'shapes[0].emision'", "did you mean 'emission'"]),
    ("unknown material field",
     lambda d: d["materials"]["white"].update(albedo=[1, 1, 1]),
     ["field 'materials.white.albedo'"]),
    ("unknown integrator field",
     lambda d: d.update(integrator={"max_depth": 3}),
     ["field 'integrator.max_depth'"]),
    ("unknown shape type",
     lambda d: d["shapes"][0].update(type="disk"),
     ["field 'shapes[0].type'", "unknown shape type 'disk'"]),
    ("NaN inline quad vertex",
     lambda d: d["shapes"][0]["vertices"][2].__setitem__(1, float("nan")),
     ["<dict>", "shapes[0].vertices[2][1]", "finite", "(shape 'floor')"]),
    ("NaN inline triangles vertex",
     lambda d: d["shapes"].append({"type": "triangles", "material": "white", "name": "tri",
                                   "vertices": [[0, 0, 0], [1, 0, 0], [0, float("inf"), 0]],
                                   "indices": [[0, 1, 2]]}),
     ["<dict>", "shapes[2].vertices[2]", "not finite", "(shape 'tri')"]),
    ("no light",
     lambda d: d["shapes"].pop(1),
     ["<dict>", "field 'shapes'", "scene has no light"]),
    ("zero emission is no light",
     lambda d: d["shapes"][1].update(emission=[0, 0, 0]),
     ["scene has no light"]),
    ("zero-size resolution",
     lambda d: d["camera"].update(resolution=[0, 12]),
     ["field 'camera.resolution'", "positive"]),
    ("negative resolution",
     lambda d: d["camera"].update(resolution=[16, -1]),
     ["field 'camera.resolution'"]),
    ("resolution length",
     lambda d: d["camera"].update(resolution=[16]),
     ["field 'camera.resolution'", "[width, height]"]),
    ("emission on sphere",
     lambda d: d["shapes"].append({"type": "sphere", "center": [0, 0, 0], "radius": 1,
                                   "material": "glass", "emission": [1, 1, 1]}),
     ["field 'shapes[2].emission'", "not supported"]),
    ("wrong vector length (camera)",
     lambda d: d["camera"].update(origin=[0, 1]),
     ["field 'camera.origin'", "expected 3 numbers, got 2"]),
    ("wrong vector length (quad vertex)",
     lambda d: d["shapes"][0]["vertices"].__setitem__(0, [0, 0, 0, 1]),
     ["field 'shapes[0].vertices[0]'", "expected 3 numbers"]),
    ("quad with 3 vertices",
     lambda d: d["shapes"][0]["vertices"].pop(),
     ["field 'shapes[0].vertices'", "exactly 4"]),
    ("wrong colour length",
     lambda d: d["materials"]["white"].update(reflectance=[0.5, 0.5]),
     ["field 'materials.white.reflectance'"]),
    ("negative radius",
     lambda d: d["shapes"].append({"type": "sphere", "center": [0, 0, 0], "radius": -1, "material": "glass"}),
     ["field 'shapes[2].radius'", "> 0"]),
    ("non-numeric fov",
     lambda d: d["camera"].update(fov="40"),
     ["field 'camera.fov'", "expected a number"]),
    ("boolean is not a number",
     lambda d: d["camera"]["origin"].__setitem__(0, True),
     ["field 'camera.origin[0]'", "expected a number"]),
    ("non-numeric colour",
     lambda d: d["materials"]["white"].update(reflectance="red"),
     ["field 'materials.white.reflectance'"]),
    ("non-numeric inline vertices",
     lambda d: d["shapes"].append({"type": "triangles", "material": "white",
                                   "vertices": [[0, 0, 0], [1, 0, 0], [0, "a", 0]], "indices": [[0, 1, 2]]}),
     ["field 'shapes[2].vertices'", "expected numbers"]),
    ("index out of range",
     lambda d: d["shapes"].append({"type": "triangles", "material": "white",
                                   "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 3]]}),
     ["field 'shapes[2].indices[0]'", "out of range"]),
    ("reflectance above 1",
     lambda d: d["materials"]["white"].update(reflectance=[1.2, 0.5, 0.5]),
     ["field 'materials.white.reflectance[0]'", "<= 1"]),
    ("negative emission",
     lambda d: d["shapes"][1].update(emission=[1, -1, 1]),
     ["field 'shapes[1].emission[1]'"]),
    ("missing material",
     lambda d: d["shapes"][0].pop("material"),
     ["field 'shapes[0].material'", "missing"]),
    ("missing camera",
     lambda d: d.pop("camera"),
     ["field 'camera'", "missing"]),
    ("fov out of range",
     lambda d: d["camera"].update(fov=180),
     ["field 'camera.fov'"]),
    ("up parallel to view",
     lambda d: d["camera"].update(up=[0, 0, 1]),
     ["field 'camera.up'"]),
    ("conductor without roughness",
     lambda d: d["materials"].update(c={"type": "conductor", "material": "Au"}),
     ["materials.c.roughness"]),
    ("conductor unknown preset",
     lambda d: d["materials"].update(c={"type": "conductor", "material": "Pt", "alpha": 0.1}),
     ["materials.c.material", "unknown conductor preset 'Pt'"]),
    ("conductor zero roughness",
     lambda d: d["materials"].update(c={"type": "conductor", "material": "Ag", "roughness": 0}),
     ["materials.c.roughness"]),
    ("bad transform op",
     lambda d: d["shapes"][0].update(transform=[{"translate": [1, 0, 0], "scale": 2}]),
     ["field 'shapes[0].transform[0]'", "exactly one key"]),
    ("unknown transform op",
     lambda d: d["shapes"][0].update(transform=[{"shear": 1}]),
     ["field 'shapes[0].transform[0].shear'"]),
    ("projective matrix",
     lambda d: d["shapes"][0].update(transform=[{"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]}]),
     ["field 'shapes[0].transform[0].matrix'", "last row"]),
    ("zero scale",
     lambda d: d["shapes"][0].update(transform=[{"scale": [1, 0, 1]}]),
     ["field 'shapes[0].transform[0].scale'"]),
    ("non-uniform scale on sphere",
     lambda d: d["shapes"].append({"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "glass",
                                   "transform": [{"scale": [1, 2, 1]}]}),
     ["field 'shapes[2].transform'", "uniform"]),
    ("duplicate shape name",
     lambda d: d["shapes"][0].update(name="light"),
     ["field 'shapes[1].name'", "duplicate shape name 'light'"]),
    ("box min > max",
     lambda d: d["shapes"].append({"type": "box", "min": [0, 0, 0], "max": [1, -1, 1], "material": "white"}),
     ["field 'shapes[2].max'"]),
    ("non-integer max_segments",
     lambda d: d.update(integrator={"max_segments": 2.5}),
     ["field 'integrator.max_segments'"]),
]


@pytest.mark.parametrize("mutate, fragments", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input(mutate, fragments):
    raises(_mut(mutate), *fragments)


def test_bad_input_names_the_scene_file(tmp_path):
    d = base_scene()
    d["shapes"][0]["material"] = "glas"
    p = tmp_path / "x.json"
    p.write_text(json.dumps(d))
    e = raises(None, f"{p}: field 'shapes[0].material': unknown material 'glas' (known: white, black, glass)",
               path=p)
    assert e.file == str(p) and e.field == "shapes[0].material"


def test_invalid_json_and_duplicate_keys(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"camera": {,}}')
    raises(None, str(p), "invalid JSON at line 1", path=p)
    p.write_text('{"camera": {}, "camera": {}}')
    raises(None, str(p), "duplicate key 'camera'", path=p)
    raises(None, "scene file not found", path=tmp_path / "missing.json")


def test_missing_mesh_file_lists_folders(tmp_path, monkeypatch):
    envdir = tmp_path / "env"
    monkeypatch.setenv("PYRENDER_PMC_ASSETS", str(envdir))
    d = base_scene(asset_paths=["meshes"])
    d["shapes"].insert(1, {"type": "mesh", "file": "nothere.ply", "material": "white"})
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(d))
    with pytest.raises(SceneError) as ei:
        load_scene(scene, assets=tmp_path / "extra")
    msg = str(ei.value)
    for frag in (str(scene), "field 'shapes[1].file'", "mesh file 'nothere.ply' not found", str(envdir),
                 str(tmp_path / "extra"), str(tmp_path / "meshes"), str(tmp_path), os.getcwd(),
                 "PYRENDER_PMC_ASSETS"):
        assert frag in msg, (frag, msg)
    # the searched folders are listed in search order
    order = [msg.index(str(f)) for f in (envdir, tmp_path / "extra", tmp_path / "meshes")]
    assert order == sorted(order)


def test_nan_vertex_in_mesh_file(tmp_path):
    mesh = tmp_path / "bad.obj"
    write_obj(mesh, [(0, 0, 0), (1, 0, 0), (0, float("nan"), 0)], [(0, 1, 2)])
    d = base_scene()
    d["shapes"].append({"type": "mesh", "file": str(mesh), "material": "white", "name": "broken"})
    raises(d, "<dict>", "field 'shapes[2].file'", str(mesh), "'broken'", "not finite")


def test_unreadable_mesh_file(tmp_path):
    mesh = tmp_path / "junk.ply"
    mesh.write_bytes(b"this is not a ply file")
    d = base_scene()
    d["shapes"].append({"type": "mesh", "file": str(mesh), "material": "white"})
    raises(d, "field 'shapes[2].file'", "junk.ply")


# ----------------------------------------------------------------------------- degenerate triangles

def test_degenerate_triangles_dropped_with_one_warning():
    d = base_scene()
    d["shapes"].append({"type": "triangles", "material": "white", "name": "tris",
                        "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [0, 0, 0]],
                        "indices": [[0, 1, 2],      # fine
                                    [0, 1, 3],      # collinear
                                    [0, 4, 2],      # two equal corners
                                    [1, 1, 1],      # a point
                                    [2, 1, 0]]})    # fine (other side)
    with pytest.warns(UserWarning) as rec:
        s = load_scene(d)
    mine = [w for w in rec if "degenerate" in str(w.message)]
    assert len(mine) == 1
    assert "dropped 3 degenerate" in str(mine[0].message) and "'tris'" in str(mine[0].message)
    assert s.warnings == [str(mine[0].message)]
    info = s.shapes[2]
    assert info.n_triangles == 2 and s.n_triangles == 6
    np.testing.assert_array_equal(shape_tris(s, "tris")[1], [[0, 1, 0], [1, 0, 0], [0, 0, 0]])


def test_tiny_but_valid_triangles_are_kept():
    # a big mesh with a small, well-shaped triangle: relative tolerance must keep it
    d = base_scene()
    d["shapes"].append({"type": "triangles", "material": "white", "name": "t",
                        "vertices": [[0, 0, 0], [1000, 0, 0], [0, 1000, 0], [0, 0, 0.01], [0.01, 0, 0.01],
                                     [0, 0.01, 0.01]],
                        "indices": [[0, 1, 2], [3, 4, 5]]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = load_scene(d)
    assert s.shapes[2].n_triangles == 2


# ---------------------------------------------------------------------------------- Cornell box

@pytest.fixture(scope="module")
def cornell():
    return load_scene(CORNELL)


def test_cornell_walls_face_into_the_box(cornell):
    center = np.array([278.0, 274.4, 279.6])
    for name in ("floor", "ceiling", "back_wall", "red_wall", "green_wall"):
        tris = shape_tris(cornell, name)
        assert len(tris) == 2
        n = geo_normals(tris)
        to_center = center - tris.mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", n, to_center) > 0), name
    np.testing.assert_allclose(geo_normals(shape_tris(cornell, "floor")), [[0, 1, 0]] * 2, atol=1e-6)
    np.testing.assert_allclose(geo_normals(shape_tris(cornell, "ceiling")), [[0, -1, 0]] * 2, atol=1e-6)
    assert np.all(geo_normals(shape_tris(cornell, "back_wall"))[:, 2] < -0.99)


def test_cornell_light(cornell):
    tris = shape_tris(cornell, "light")
    np.testing.assert_allclose(geo_normals(tris), [[0, -1, 0]] * 2, atol=1e-6)
    info = [s for s in cornell.shapes if s.name == "light"][0]
    em = cornell.tri_emission[info.first_triangle:info.first_triangle + 2]
    np.testing.assert_allclose(em, [[18.4, 15.6, 8.0]] * 2, rtol=1e-6)
    assert cornell.materials[cornell.tri_material[info.first_triangle]].type == MAT_NULL_BSDF
    assert cornell.n_lights == 2 and int(np.count_nonzero(cornell.tri_emission.max(axis=1))) == 2
    assert np.all(tris[:, :, 1] == np.float32(548.7))


def test_cornell_block_sides_outward(cornell):
    names = [f"tall_block_side_{i}" for i in range(4)] + ["tall_block_top"]
    block = np.concatenate([shape_tris(cornell, n) for n in names])
    center = block.reshape(-1, 3).mean(axis=0)
    center[1] = 165.0
    for name in names:
        tris = shape_tris(cornell, name)
        n = geo_normals(tris)
        out = tris.mean(axis=1) - center
        assert np.all(np.einsum("ij,ij->i", n, out) > 0), name
    for i in range(4):
        n = geo_normals(shape_tris(cornell, f"tall_block_side_{i}"))
        assert np.all(np.abs(n[:, 1]) < 1e-6)                  # vertical sides
    np.testing.assert_allclose(geo_normals(shape_tris(cornell, "tall_block_top")), [[0, 1, 0]] * 2, atol=1e-6)
    ys = np.concatenate([shape_tris(cornell, f"tall_block_side_{i}") for i in range(4)])[..., 1]
    assert set(np.unique(ys).tolist()) == {0.0, 330.0}


def test_cornell_red_wall_at_large_x(cornell):
    red = shape_tris(cornell, "red_wall")
    assert np.all(red[..., 0] > 549) and np.all(red[..., 0] < 557)
    assert cornell.materials[cornell.tri_material[[s.name for s in cornell.shapes].index("red_wall") * 2]].albedo \
        == (0.65, 0.05, 0.05)
    green = shape_tris(cornell, "green_wall")
    assert np.all(green[..., 0] == 0)


def test_cornell_sphere_camera_integrator(cornell):
    assert cornell.n_spheres == 1 and cornell.n_triangles == 22
    np.testing.assert_array_equal(cornell.spheres[0], [185, 165, 170, 75])
    glass = cornell.materials[cornell.sphere_material[0]]
    assert glass.type == MAT_DIELECTRIC and glass.ior == pytest.approx(1.5) and glass.specular
    c = cornell.camera
    np.testing.assert_array_equal(c.origin, [278, 273, -800])
    np.testing.assert_array_equal(c.target, [278, 273, 0])
    np.testing.assert_array_equal(c.up, [0, 1, 0])
    assert (c.fov, c.width, c.height) == (37.5, 256, 256)
    assert (cornell.max_segments, cornell.rr_start) == (32, 5)
    assert cornell.source == str(CORNELL) and cornell.warnings == []


def test_cornell_white_is_073(cornell):
    w = cornell.materials[cornell.material_index("white")]
    assert w.albedo == (0.73, 0.73, 0.73) and w.type == MAT_DIFFUSE


# ------------------------------------------------------------------------------------ transforms

def _one_tri_scene(transform, normals=None):
    d = base_scene()
    shape = {"type": "triangles", "material": "white", "name": "t",
             "vertices": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "indices": [[0, 1, 2]], "transform": transform}
    if normals is not None:
        shape["normals"] = normals
    d["shapes"].append(shape)
    return load_scene(d)


def test_transform_order():
    a = shape_tris(_one_tri_scene([{"translate": [1, 0, 0]}, {"scale": 2}]), "t")
    b = shape_tris(_one_tri_scene([{"scale": 2}, {"translate": [1, 0, 0]}]), "t")
    np.testing.assert_allclose(a[0], [[4, 0, 0], [2, 2, 0], [2, 0, 2]])
    np.testing.assert_allclose(b[0], [[3, 0, 0], [1, 2, 0], [1, 0, 2]])


def test_rotate_right_handed_degrees():
    t = shape_tris(_one_tri_scene([{"rotate": {"axis": [0, 0, 2], "angle": 90}}]), "t")
    np.testing.assert_allclose(t[0], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-6)
    t = shape_tris(_one_tri_scene([{"rotate": {"axis": [0, 0, 1], "angle": 90}}, {"translate": [0, 0, 5]}]), "t")
    np.testing.assert_allclose(t[0], [[0, 1, 5], [-1, 0, 5], [0, 0, 6]], atol=1e-6)


def test_matrix_row_major_and_composition():
    m = [[0, -1, 0, 10], [1, 0, 0, 20], [0, 0, 1, 30], [0, 0, 0, 1]]      # rot z 90 + translate
    a = shape_tris(_one_tri_scene([{"matrix": m}]), "t")
    b = shape_tris(_one_tri_scene([{"rotate": {"axis": [0, 0, 1], "angle": 90}},
                                   {"translate": [10, 20, 30]}]), "t")
    np.testing.assert_allclose(a, b, atol=1e-5)
    flat = shape_tris(_one_tri_scene([{"matrix": sum(m, [])}]), "t")
    np.testing.assert_allclose(flat, a)
    c = shape_tris(_one_tri_scene([{"scale": [1, 2, 3]}, {"matrix": m}]), "t")
    np.testing.assert_allclose(c[0], [[10, 21, 30], [8, 20, 30], [10, 20, 33]], atol=1e-5)


def test_normals_under_nonuniform_scale():
    n0 = np.array([1, 1, 1]) / math.sqrt(3)
    s = _one_tri_scene([{"scale": [1, 4, 2]}], normals=[n0.tolist()] * 3)
    tri = shape_tris(s, "t")
    idx = [x.name for x in s.shapes].index("t")
    n = s.normals[s.shapes[idx].first_triangle]
    expect = np.array([1, 1 / 4, 1 / 2])
    expect /= np.linalg.norm(expect)
    np.testing.assert_allclose(n, [expect] * 3, atol=1e-6)
    # still perpendicular to the transformed (flat) triangle, and the same side as the geometric normal
    e1, e2 = tri[0, 1] - tri[0, 0], tri[0, 2] - tri[0, 0]
    assert abs(np.dot(n[0], e1)) < 1e-5 and abs(np.dot(n[0], e2)) < 1e-5
    assert np.dot(n[0], geo_normals(tri)[0]) > 0.999


def test_negative_determinant_keeps_normals_outward():
    d = base_scene()
    d["shapes"].append({"type": "box", "min": [1, 2, 3], "max": [2, 4, 7], "material": "white", "name": "b",
                        "transform": [{"scale": [-1, 1, 1]}, {"translate": [0, 1, 0]}]})
    s = load_scene(d)
    tris = shape_tris(s, "b")
    assert len(tris) == 12
    center = tris.reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(center, [-1.5, 4, 5])
    n = geo_normals(tris)
    assert np.all(np.einsum("ij,ij->i", n, tris.mean(axis=1) - center) > 0)
    # a mirrored light still emits downward
    d = base_scene()
    d["shapes"][1]["transform"] = [{"scale": [1, 1, -1]}]
    light = shape_tris(load_scene(d), "light")
    before = geo_normals(shape_tris(load_scene(base_scene()), "light"))
    np.testing.assert_allclose(geo_normals(light), before, atol=1e-6)


def test_mirror_keeps_shading_normals_consistent():
    n0 = [0.0, 0.0, 1.0]
    d = base_scene()
    d["shapes"].append({"type": "triangles", "material": "white", "name": "t",
                        "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "indices": [[0, 1, 2]],
                        "normals": [n0] * 3, "transform": [{"scale": [-1, 1, 1]}]})
    s = load_scene(d)
    i = s.shapes[2].first_triangle
    g = geo_normals(s.positions[i:i + 1])[0]
    np.testing.assert_allclose(g, [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(s.normals[i], [[0, 0, 1]] * 3, atol=1e-6)


def test_box_outward_and_flip_normals():
    d = base_scene()
    d["shapes"].append({"type": "box", "min": [-1, -1, -1], "max": [1, 2, 3], "material": "white", "name": "b"})
    d["shapes"].append({"type": "box", "min": [-1, -1, -1], "max": [1, 2, 3], "material": "white", "name": "c",
                        "flip_normals": True})
    s = load_scene(d)
    b, c = shape_tris(s, "b"), shape_tris(s, "c")
    center = np.array([0, 0.5, 1])
    nb = geo_normals(b)
    assert np.all(np.einsum("ij,ij->i", nb, b.mean(axis=1) - center) > 0)
    np.testing.assert_allclose(geo_normals(c), -nb, atol=1e-6)
    # every axis direction twice
    np.testing.assert_allclose(np.sort(np.round(nb, 6), axis=0),
                               np.sort(np.repeat(np.vstack([np.eye(3), -np.eye(3)]), 2, axis=0), axis=0))


def test_sphere_transform():
    d = base_scene()
    d["shapes"].append({"type": "sphere", "center": [1, 0, 0], "radius": 0.5, "material": "glass",
                        "transform": [{"scale": 2}, {"rotate": {"axis": [0, 1, 0], "angle": 90}},
                                      {"translate": [0, 3, 0]}]})
    s = load_scene(d)
    np.testing.assert_allclose(s.spheres[0], [0, 3, -2, 1], atol=1e-6)
    assert s.sphere_material.tolist() == [2]
    assert s.shapes[2].kind == "sphere" and s.shapes[2].n_triangles == 0


# ------------------------------------------------------------------------------- dict vs file, meshes

def _assert_same_scene(a, b):
    for f in ("positions", "normals", "uvs", "tri_material", "tri_emission", "spheres", "sphere_material"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.materials == b.materials
    for f in ("origin", "target", "up"):
        np.testing.assert_array_equal(getattr(a.camera, f), getattr(b.camera, f))
    assert (a.camera.fov, a.camera.width, a.camera.height) == (b.camera.fov, b.camera.width, b.camera.height)
    assert (a.max_segments, a.rr_start) == (b.max_segments, b.rr_start)
    assert [(s.name, s.kind, s.first_triangle, s.n_triangles, s.material, s.emitter) for s in a.shapes] == \
           [(s.name, s.kind, s.first_triangle, s.n_triangles, s.material, s.emitter) for s in b.shapes]


def test_dict_and_file_give_the_same_scene(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a = load_scene(CORNELL)
    b = load_scene(json.loads(CORNELL.read_text()))
    _assert_same_scene(a, b)
    assert b.source is None

    write_obj(tmp_path / "tri.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    d = base_scene()
    d["shapes"].append({"type": "mesh", "file": "tri.obj", "material": "white"})
    (tmp_path / "s.json").write_text(json.dumps(d))
    _assert_same_scene(load_scene(tmp_path / "s.json"), load_scene(d))


def test_mesh_normals_smooth_option(tmp_path):
    verts = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0.2)]
    faces = [(0, 1, 2), (2, 1, 3)]
    nn = np.array([(0, 0, 1), (0.1, 0, 1), (0, 0.1, 1), (0.1, 0.1, 1)])
    write_obj(tmp_path / "n.obj", verts, faces, normals=nn.tolist())
    write_obj(tmp_path / "flat.obj", verts, faces)

    def load(file, **opt):
        d = base_scene()
        d["shapes"].append({"type": "mesh", "file": str(tmp_path / file), "material": "white", **opt})
        s = load_scene(d)
        return s.normals[s.shapes[2].first_triangle:], s.positions[s.shapes[2].first_triangle:]

    n, p = load("n.obj")
    assert n.shape == (2, 3, 3)
    unit = nn / np.linalg.norm(nn, axis=1, keepdims=True)
    # whatever vertex order trimesh uses, each corner's normal is the file normal of that position
    for t in range(2):
        for c in range(3):
            k = [i for i, v in enumerate(verts) if np.allclose(v, p[t, c])][0]
            np.testing.assert_allclose(n[t, c], unit[k], atol=1e-6)
    n, _ = load("n.obj", smooth=False)
    assert not n.any()
    n, _ = load("flat.obj")
    assert not n.any()
    n, _ = load("flat.obj", smooth=True)
    assert np.allclose(np.linalg.norm(n, axis=2), 1, atol=1e-5)


def test_glb_scene_is_concatenated(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    a = trimesh.creation.box(extents=[1, 1, 1])
    b = trimesh.creation.box(extents=[1, 1, 1])
    sc = trimesh.Scene()
    sc.add_geometry(a, transform=trimesh.transformations.translation_matrix([5, 0, 0]))
    sc.add_geometry(b)
    sc.export(str(tmp_path / "two.glb"))
    d = base_scene()
    d["shapes"].append({"type": "mesh", "file": str(tmp_path / "two.glb"), "material": "white", "name": "m",
                        "smooth": False})
    s = load_scene(d)
    t = shape_tris(s, "m")
    assert len(t) == 24
    np.testing.assert_allclose(t.reshape(-1, 3).min(axis=0), [-0.5, -0.5, -0.5])
    np.testing.assert_allclose(t.reshape(-1, 3).max(axis=0), [5.5, 0.5, 0.5])


def test_emitting_mesh(tmp_path):
    write_obj(tmp_path / "tri.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    d = base_scene()
    d["shapes"].pop(1)
    d["shapes"].append({"type": "mesh", "file": "tri.obj", "material": "black", "emission": 5})
    d["asset_paths"] = [str(tmp_path)]
    s = load_scene(d)
    assert s.n_lights == 1 and s.tri_emission[-1].tolist() == [5, 5, 5]


# --------------------------------------------------------------------------------- asset search path

def test_asset_search_order(tmp_path, monkeypatch):
    folders = {k: tmp_path / k for k in ("env", "arg", "paths", "scene", "cwd")}
    for i, (k, f) in enumerate(folders.items()):
        f.mkdir()
        write_obj(f / "m.obj", [(i, 0, 0), (i + 1, 0, 0), (i, 1, 0)], [(0, 1, 2)])
    scene_file = folders["scene"] / "s.json"
    d = base_scene(asset_paths=["../paths"])
    d["shapes"].append({"type": "mesh", "file": "m.obj", "material": "white", "name": "m"})
    scene_file.write_text(json.dumps(d))
    monkeypatch.chdir(folders["cwd"])
    monkeypatch.setenv("PYRENDER_PMC_ASSETS", os.pathsep.join([str(tmp_path / "nope"), str(folders["env"])]))

    def picked():
        s = load_scene(scene_file, assets=folders["arg"])
        x0 = float(shape_tris(s, "m")[..., 0].min())
        return list(folders)[int(round(x0))]

    order = []
    for k in list(folders):
        order.append(picked())
        (folders[k] / "m.obj").unlink()
    assert order == ["env", "arg", "paths", "scene", "cwd"]
    with pytest.raises(SceneError, match="not found"):
        picked()


def test_assets_argument_list_and_absolute_file(tmp_path, monkeypatch):
    monkeypatch.delenv("PYRENDER_PMC_ASSETS", raising=False)
    (tmp_path / "b").mkdir()
    write_obj(tmp_path / "b" / "m.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)])
    d = base_scene()
    d["shapes"].append({"type": "mesh", "file": "m.obj", "material": "white"})
    s = load_scene(d, assets=[tmp_path / "a", str(tmp_path / "b")])
    assert s.shapes[2].source == str(tmp_path / "b" / "m.obj")
    d["shapes"][2]["file"] = str(tmp_path / "b" / "m.obj")
    assert load_scene(d).n_triangles == 5
    d["shapes"][2]["file"] = str(tmp_path / "a" / "m.obj")
    raises(d, "absolute path", "shapes[2].file")


# ---------------------------------------------------------------------------------------- dragon

@pytest.mark.skipif(not DRAGON_MESH.exists(), reason="shared dragon mesh not available")
def test_dragon_scene_loads_fast():
    import trimesh  # noqa: F401  (import time is not load time)
    load_scene(DRAGON)                       # warm the OS file cache
    t0 = time.perf_counter()
    s = load_scene(DRAGON)
    dt = time.perf_counter() - t0
    assert dt < 1.0, f"dragon took {dt:.2f} s"
    dragon = s.shapes[0]
    assert dragon.kind == "mesh" and dragon.n_triangles == 100_000 and s.warnings == []
    p = s.positions[:100_000].reshape(-1, 3)
    np.testing.assert_allclose(p.min(axis=0)[[0, 1]], [-7.0467, 0], atol=1e-3)
    np.testing.assert_allclose(p.max(axis=0)[1], 9.9399, atol=1e-3)
    assert np.allclose(np.linalg.norm(s.normals[:100_000], axis=2), 1, atol=1e-4)   # smooth glass
    glass = s.materials[s.tri_material[0]]
    assert glass.type == MAT_DIELECTRIC and glass.ior == pytest.approx(1.5)
    assert (s.camera.width, s.camera.height) == (320, 240)
    assert s.n_lights == 2
    # the light faces the dragon's head
    light = shape_tris(s, "light")
    head = p[(p[:, 0] < -3) & (p[:, 1] > 6)].mean(axis=0)
    to_head = head - light.mean(axis=(0, 1))
    assert np.dot(geo_normals(light)[0], to_head / np.linalg.norm(to_head)) > 0.99


def test_dragon_missing_mesh_error_is_helpful(monkeypatch, tmp_path):
    d = json.loads(DRAGON.read_text())
    d["asset_paths"] = ["does-not-exist"]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PYRENDER_PMC_ASSETS", raising=False)
    raises(d, "<dict>", "shapes[0].file", "stanford_dragon_100k.ply", "PYRENDER_PMC_ASSETS")
