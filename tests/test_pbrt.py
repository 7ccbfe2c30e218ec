"""pbrt-v4 importer (pyrender_pmc/interop/pbrt.py): tokenizer, parser errors, transforms and
handedness, textures, and the shared Bitterli scenes (veach-ajar, cornell-box)."""
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from pyrender_pmc.errors import SceneError
from pyrender_pmc.interop.pbrt_tokenizer import tokenize
from pyrender_pmc.scene.loader import load_scene
from pyrender_pmc.scene.types import MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_MIRROR

SHARED = Path(__file__).parents[1].parent / "shared/scenes/pbrt"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="shared pbrt scenes not present")

HEADER = """LookAt 0 0 -3  0 0 0  0 1 0
Camera "perspective" "float fov" [ 40 ]
Film "rgb" "integer xresolution" [ 32 ] "integer yresolution" [ 32 ]
WorldBegin
"""
# a light facing -z (toward the camera at z = -3), 1 unit wide, centred at (x, 0, 0)
LIGHT = """AttributeBegin
  AreaLightSource "diffuse" "rgb L" [ 4 4 4 ]
  Translate {x} 0 0
  Shape "trianglemesh" "integer indices" [ 0 1 2 0 2 3 ]
     "point3 P" [ -0.5 -0.5 0   -0.5 0.5 0   0.5 0.5 0   0.5 -0.5 0 ]
AttributeEnd
"""


def write(tmp_path, text, name="s.pbrt"):
    f = tmp_path / name
    f.write_text(text)
    return f


def load(tmp_path, text, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_scene(write(tmp_path, text), **kw)


# ------------------------------------------------------------------------------------ tokenizer

def test_tokenizer_comments_strings_arrays():
    src, toks = tokenize('Shape "trianglemesh" # a comment with "quotes" and [brackets]\n'
                         '  "point3 P" [ 1 2 3\n 4 5 6 # mid-array comment ]\n 7 8 9 ]\n'
                         '  "string s" "a \\"quoted\\" word" "bool b" true "string l" [ "x" "y" ]', "t.pbrt")
    kinds = [t.kind for t in toks]
    assert kinds == ["word", "string", "string", "array", "string", "string", "string", "word", "string", "array"]
    np.testing.assert_array_equal(toks[3].value, np.arange(1, 10, dtype=float))
    assert toks[5].value == 'a "quoted" word'
    assert toks[9].value == ["x", "y"]
    assert src.line(toks[4].pos) == 5


def test_tokenizer_big_array_is_vectorised():
    n = 300_000
    text = 'Shape "trianglemesh" "point3 P" [ ' + " ".join(["1.5"] * (3 * n)) + " ]"
    import time
    t = time.perf_counter()
    _, toks = tokenize(text, "big.pbrt")
    assert time.perf_counter() - t < 2.0
    assert toks[-1].value.shape == (3 * n,)


@pytest.mark.parametrize("text, message", [
    ('WorldBegin\nShape "trianglemesh\n  "point3 P" [ 0 0 0 ]\n',
     r"s.pbrt: line 2: unterminated string \(a string must close on its line\) \(at '\"trianglemesh'\)"),
    ('WorldBegin\n\nFoo "bar"\n', r"s.pbrt: line 3: unknown directive 'Foo' \(at 'Foo'\)"),
    ('WorldBegin\nMaterial "diffuse" "rgb reflectance" [ 0.5 0.5 ]\n',
     r"line 2: Material: parameter \"rgb reflectance\": expected 3 values, got 2"),
    ('WorldBegin\nShape "trianglemesh" "integer indices" [0 1 2] "point3 P" [ 0 0 0 1 0 0 0 1 ]\n',
     r"line 2: Shape: parameter \"point3 P\": expected a multiple of 3 values, got 8"),
    ('LookAt 0 0 0  0 0 1  0 1\nWorldBegin\n', r"line 1: LookAt expects 9 numbers, got 8"),
    ('WorldBegin\nShape "trianglemesh" "point3 P" [ 0 0 0\n', r"line 2: unterminated '\['"),
    ('WorldBegin\n]\n', r"line 2: unexpected '\]' without a matching '\['"),
    ('WorldBegin\nShape "trianglemesh" "integer indices" [ 0 1 5 ] "point3 P" [ 0 0 0 1 0 0 0 1 0 ]\n',
     r"line 2: Shape \"trianglemesh\": index 5 out of range \(there are 3 vertices\)"),
    ('WorldBegin\nNamedMaterial "nope"\n', r"line 2: NamedMaterial: unknown material 'nope'"),
    ('WorldBegin\nAttributeBegin\n', r"AttributeBegin without a matching AttributeEnd"),
    ('WorldBegin\nShape "trianglemesh" "point4 P" [ 0 ]\n', r"line 2: Shape: unknown parameter type 'point4'"),
    ('WorldBegin\nCamera "perspective"\n', r"line 2: Camera is not allowed inside the world block"),
    ('Camera "orthographic"\nWorldBegin\n', r'line 1: Camera "orthographic" is not supported'),
    ('WorldBegin\nLightSource "infinite" "rgb L" [1 1 1]\n', r'line 2: LightSource "infinite" \(an environment light\) is not supported'),
    ('WorldBegin\nInclude "missing.pbrt"\n', r"line 2: Include file 'missing.pbrt' not found"),
])
def test_malformed(tmp_path, text, message):
    with pytest.raises(SceneError, match=message):
        load(tmp_path, text)


def test_no_light(tmp_path):
    with pytest.raises(SceneError, match="scene has no area light"):
        load(tmp_path, HEADER + 'Shape "sphere"\n')


# ------------------------------------------------------------------------ transforms, orientation

def _geo_normal(s, i=0):
    p = s.positions[i].astype(np.float64)
    n = np.cross(p[1] - p[0], p[2] - p[0])
    return n / np.linalg.norm(n)


def test_transforms_compose_like_pbrt(tmp_path):
    s = load(tmp_path, HEADER + LIGHT.format(x=0) + """
AttributeBegin
  Translate 1 2 3
  Rotate 90 0 0 1
  Scale 2 2 2
  Shape "trianglemesh" "point3 P" [ 1 0 0  0 1 0  0 0 1 ]
AttributeEnd
AttributeBegin
  Transform [ 1 0 0 0  0 1 0 0  0 0 1 0  5 6 7 1 ]
  ConcatTransform [ 2 0 0 0  0 2 0 0  0 0 2 0  0 0 0 1 ]
  Shape "trianglemesh" "point3 P" [ 1 0 0  0 1 0  0 0 1 ]
AttributeEnd
""")
    # ctm = T R S, points are column vectors: (1,0,0) -> S (2,0,0) -> R (0,2,0) -> T (1,4,3)
    np.testing.assert_allclose(s.positions[2, 0], [1, 4, 3], atol=1e-6)
    np.testing.assert_allclose(s.positions[2, 1], [-1, 2, 3], atol=1e-6)
    # Transform is column-major (translation in the last four numbers)
    np.testing.assert_allclose(s.positions[3, 0], [7, 6, 7], atol=1e-6)


def test_orientation_reverse_and_mirror(tmp_path):
    tri = 'Shape "trianglemesh" "point3 P" [ 0 0 0  1 0 0  0 1 0 ]\n'        # (p1-p0)x(p2-p0) = +z
    s = load(tmp_path, HEADER + LIGHT.format(x=0) + tri
             + "AttributeBegin\nReverseOrientation\n" + tri + "AttributeEnd\n"
             + "AttributeBegin\nScale 1 1 -1\n" + tri + "AttributeEnd\n"               # mirror: pbrt flips
             + "AttributeBegin\nScale -1 1 1\nReverseOrientation\n" + tri + "AttributeEnd\n"
             + "AttributeBegin\nReverseOrientation\n"
               'Shape "trianglemesh" "point3 P" [ 0 0 0  1 0 0  0 1 0 ] "normal N" [ 0 0 1 0 0 1 0 0 1 ]\n'
               "AttributeEnd\n")
    np.testing.assert_allclose(_geo_normal(s, 2), [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(_geo_normal(s, 3), [0, 0, -1], atol=1e-6)
    # Scale 1 1 -1 alone: the object-space +z side maps to world -z, and pbrt keeps that side
    np.testing.assert_allclose(_geo_normal(s, 4), [0, 0, -1], atol=1e-6)
    # mirror in x XOR reverse: world +z stays (object +z -> world +z, reversed once by RO, once by the mirror)
    np.testing.assert_allclose(_geo_normal(s, 5), [0, 0, -1], atol=1e-6)
    # with normals the (reversed) shading normal decides: N = +z reversed -> -z
    np.testing.assert_allclose(_geo_normal(s, 6), [0, 0, -1], atol=1e-6)
    np.testing.assert_allclose(s.normals[6, 0], [0, 0, -1], atol=1e-6)


def test_camera_from_pbrt(tmp_path):
    s = load(tmp_path, HEADER.replace("[ 32 ] \"integer yresolution\" [ 32 ]",
                                      "[ 40 ] \"integer yresolution\" [ 80 ]") + LIGHT.format(x=0)
             + 'Integrator "path" "integer maxdepth" [ 7 ]\n'.replace("Integrator", "#"))
    c = s.camera
    assert c.handedness == "left"
    np.testing.assert_allclose(c.origin, [0, 0, -3])
    f = (c.target - c.origin) / np.linalg.norm(c.target - c.origin)
    np.testing.assert_allclose(f, [0, 0, 1], atol=1e-12)
    # portrait: pbrt's fov 40 is horizontal (the shorter axis); ours is vertical
    assert c.fov == pytest.approx(math.degrees(2 * math.atan(math.tan(math.radians(20)) * 2)))
    assert s.max_segments == 6          # pbrt's default maxdepth 5 + 1
    s = load(tmp_path, 'Integrator "path" "integer maxdepth" [ 7 ]\nScale -1 1 1\n' + HEADER + LIGHT.format(x=0))
    assert s.max_segments == 8
    assert s.camera.handedness == "right"   # a mirrored camera transform is a right-handed camera


def _render(scene, res=(32, 32), spp=4):
    import pyrender_pmc
    return pyrender_pmc.render(scene, spp=spp, resolution=res, seed=1).image


def test_marker_on_the_left_renders_on_the_left(tmp_path):
    """pbrt's camera: image right = up x forward. LookAt from z = -3 toward +z with +y up puts world
    -x on the left of the image; a bright quad at x = -1 must render in the left half (our own
    right-handed JSON camera would show it on the right)."""
    img = _render(load(tmp_path, HEADER + LIGHT.format(x=-1)))
    lum = img.mean(axis=2)
    left, right = lum[:, :16].mean(), lum[:, 16:].mean()
    assert left > 10 * max(right, 1e-6), (left, right)


def test_textured_quad_renders_its_texture(tmp_path):
    import OpenImageIO as oiio
    # a 2x2 checker of 2x2-texel blocks: bilinear lookups inside a quadrant give the block's value
    tex = np.zeros((4, 4, 3), np.float32)
    tex[:2, :2] = 0.9                    # row 0 = top of the image = v 1: top-left block bright
    tex[2:, 2:] = 0.3
    spec = oiio.ImageSpec(4, 4, 3, oiio.FLOAT)
    out = oiio.ImageOutput.create(str(tmp_path / "checker.exr"))
    out.open(str(tmp_path / "checker.exr"), spec)
    out.write_image(tex)
    out.close()
    s = load(tmp_path, """LookAt 0 0 -3  0 0 0  0 1 0
Camera "perspective" "float fov" [ 36.869897645844 ]
Film "rgb" "integer xresolution" [ 32 ] "integer yresolution" [ 32 ]
Integrator "path" "integer maxdepth" [ 1 ]
WorldBegin
Texture "checker" "spectrum" "imagemap" "string filename" [ "checker.exr" ] "string filter" "point"
Material "diffuse" "texture reflectance" [ "checker" ]
Shape "trianglemesh" "integer indices" [ 0 1 2 0 2 3 ]
   "point3 P" [ -1 -1 0  1 -1 0  1 1 0  -1 1 0 ]  "point2 uv" [ 0 0  1 0  1 1  0 1 ]
AttributeBegin
  AreaLightSource "diffuse" "rgb L" [ 1 1 1 ]
  Shape "trianglemesh" "integer indices" [ 0 1 2 0 2 3 ]
     "point3 P" [ -50 -50 -4  50 -50 -4  50 50 -4  -50 50 -4 ]
AttributeEnd
""")
    assert len(s.textures) == 1 and s.materials[s.tri_material[0]].texture == 0
    np.testing.assert_array_equal(s.textures[0], tex)
    img = _render(s, spp=4).mean(axis=2)
    # fov = 2 atan(1/3): the quad fills the image exactly, u = (x + 0.5) / 32; the exact part of
    # each block is u in [1/8, 3/8] (and [5/8, 7/8]): pixels 5..10 (and 21..26)
    a, b = slice(5, 11), slice(21, 27)
    q = {"tl": img[a, a].mean(), "tr": img[a, b].mean(), "bl": img[b, a].mean(), "br": img[b, b].mean()}
    assert q["tl"] > 0.05
    assert q["tl"] / q["br"] == pytest.approx(3.0, rel=0.15), q        # albedo 0.9 vs 0.3
    assert q["tr"] < 1e-6 and q["bl"] < 1e-6, q                         # black texels


def test_missing_texture_falls_back(tmp_path):
    with pytest.warns(UserWarning, match=r'image file "nope.png" not found; replaced by a constant 0.5 grey'):
        s = load_scene(write(tmp_path, HEADER + LIGHT.format(x=0)
                             + 'Texture "t" "spectrum" "imagemap" "string filename" "nope.png"\n'
                               'Material "diffuse" "texture reflectance" "t"\n'
                               'Shape "sphere"\n'))
    assert s.materials[s.sphere_material[0]].albedo == (0.5, 0.5, 0.5)


def test_materials_and_shapes(tmp_path):
    s = load(tmp_path, HEADER + LIGHT.format(x=0) + """
MakeNamedMaterial "cu" "string type" "conductor" "float roughness" 0.04
MakeNamedMaterial "al" "string type" "conductor" "float uroughness" 0.1 "float vroughness" 0.3
   "bool remaproughness" false "spectrum eta" "metal-Al-eta" "spectrum k" "metal-Al-k"
MakeNamedMaterial "ag" "string type" "conductor" "float roughness" 0 "spectrum eta" "metal-Ag-eta" "spectrum k" "metal-Ag-k"
MakeNamedMaterial "glass" "string type" "dielectric" "float eta" 1.33
MakeNamedMaterial "coat" "string type" "coateddiffuse" "rgb reflectance" [ 0.2 0.3 0.4 ]
NamedMaterial "cu"
Shape "sphere" "float radius" 2
NamedMaterial "glass"
AttributeBegin
  Translate 1 2 3
  Scale 3 3 3
  Shape "sphere" "float radius" 0.5
AttributeEnd
NamedMaterial "coat"
Shape "bilinearmesh" "point3 P" [ 0 0 0  1 0 0  0 1 0  1 1 0 ]
NamedMaterial "ag"
Shape "trianglemesh" "point3 P" [ 0 0 0  1 0 0  0 1 0 ]
""")
    by = {m.name: m for m in s.materials}
    assert by["cu"].type == MAT_CONDUCTOR and by["cu"].alpha == pytest.approx(0.2)      # sqrt(0.04)
    assert by["al"].alpha == pytest.approx(0.2) and by["al"].eta == pytest.approx((1.65746, 0.880369, 0.521229))
    assert by["ag"].type == MAT_MIRROR
    assert by["glass"].type == MAT_DIELECTRIC and by["glass"].ior == pytest.approx(1.33)
    assert by["coat"].type == MAT_DIFFUSE and by["coat"].albedo == pytest.approx((0.2, 0.3, 0.4))
    np.testing.assert_allclose(s.spheres, [[0, 0, 0, 2], [1, 2, 3, 1.5]], atol=1e-6)
    # bilinear patch p00 p10 p01 p11 -> triangles (p00 p10 p11), (p00 p11 p01), normal +z
    np.testing.assert_allclose(s.positions[2], [[0, 0, 0], [1, 0, 0], [1, 1, 0]])
    np.testing.assert_allclose(s.positions[3], [[0, 0, 0], [1, 1, 0], [0, 1, 0]])
    w = s.warnings[0]
    assert "anisotropic roughness (uroughness 0.1 != vroughness 0.3) replaced by their mean" in w
    assert 'imported as a "mirror"' in w and 'Material "coateddiffuse": approximated as "diffuse"' in w


def test_include_and_unsupported_listed_once(tmp_path):
    (tmp_path / "inc").mkdir()
    write(tmp_path, LIGHT.format(x=0) + '# line 7\n'
          + 'Shape "disk"\nShape "sphere" "float zmax" 0.5\nLightSource "point" "point3 from" [0 0 0]\n',
          "inc/part.pbrt")
    with pytest.warns(UserWarning) as rec:
        s = load_scene(write(tmp_path, 'Sampler "halton"\n' + HEADER + 'Include "inc/part.pbrt"\n'))
    msgs = [str(r.message) for r in rec if "pbrt import" in str(r.message)]
    assert len(msgs) == 1 and s.warnings == msgs
    m = msgs[0]
    assert "4 unsupported or approximated features" in m
    assert 's.pbrt:1: Sampler "halton": not supported, ignored' in m
    assert 'part.pbrt:8: Shape "disk": shape type not supported, skipped' in m
    assert "partial spheres" in m and 'LightSource "point": only area lights are supported' in m


# ------------------------------------------------------------------------------ shared scenes

@needs_shared
def test_veach_ajar_loads():
    with pytest.warns(UserWarning) as rec:
        s = load_scene(SHARED / "veach-ajar/veach-ajar.pbrt")
    assert s.n_triangles > 380_000 and s.n_spheres == 0
    assert s.n_lights == 2                          # the two triangles of the light quad
    assert len(s.materials) == 13 and len(s.textures) == 1       # the door's cherry wood
    assert (s.camera.width, s.camera.height, s.max_segments) == (1280, 720, 21)
    assert s.camera.handedness == "right"          # its camera transform is a mirror
    w = s.warnings[0]
    for item in ('Integrator "bdpt"', 'PixelFilter "mitchell"',
                 'Texture "Texture01": image file "textures/landscape-with-a-lake.tga" not found',
                 'Texture "Texture02": image file "textures/Good Textures_005844.tga" not found'):
        assert item in w
    # the light faces -z (its normals N), emitting into the room
    light = np.flatnonzero(s.tri_emission.max(axis=1) > 0)
    for i in light:
        assert _geo_normal(s, i)[2] < -0.99


CBOX = {  # file: (triangles, spheres, emitting triangles, materials, max_segments, warning items)
    "cornell-box.pbrt": (32, 0, 2, 3, 6, None),
    "cornell-box-silver.pbrt": (32, 0, 2, 4, 6, None),
    "cornell-box-specular.pbrt": (22, 1, 2, 5, 6, None),
    "cornell-box-volume.pbrt": (32, 0, 2, 3, 21, "participating media are not supported"),
    "cornell-box-specular-volume.pbrt": (22, 1, 2, 5, 21, "participating media are not supported"),
    "volumetric-caustic.pbrt": (12, 1, 2, 4, 11, "participating media are not supported"),
    "smallpt.pbrt": (1290, 2, 1280, 5, 6, "emitting sphere (area lights are triangles) is tessellated"),
}


@needs_shared
@pytest.mark.parametrize("name", sorted(CBOX))
def test_cornell_box_files_load(name):
    tris, sph, lights, mats, segs, warn = CBOX[name]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        s = load_scene(SHARED / "cornell-box" / name)
    assert (s.n_triangles, s.n_spheres, s.n_lights, len(s.materials), s.max_segments) == \
        (tris, sph, lights, mats, segs)
    assert s.camera.handedness == "left"
    if warn is None:
        assert s.warnings == [] and not rec
    else:
        assert len(s.warnings) == 1 and warn in s.warnings[0]


@needs_shared
def test_environment_map_refused():
    with pytest.raises(SceneError, match=r'cornell-box-environment-map.pbrt: line 17: LightSource "infinite"'):
        load_scene(SHARED / "cornell-box/cornell-box-environment-map.pbrt")


@needs_shared
def test_cornell_box_renders_red_wall_right():
    """pbrt shows the red wall (x ~ 550) on the right; our JSON box shows it on the left."""
    img = _render(load_scene(SHARED / "cornell-box/cornell-box.pbrt"), res=(24, 24), spp=4)
    left, right = img[6:18, 1:4].mean(axis=(0, 1)), img[6:18, 20:23].mean(axis=(0, 1))
    assert right[0] > 2 * right[1] and left[1] > left[0], (left, right)
