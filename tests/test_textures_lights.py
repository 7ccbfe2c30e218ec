"""Textured diffuse reflectance, two-sided emitters and the mirrored (left-handed) camera."""
import numpy as np

import pyrender_pmc as pp

RED, GREEN = np.array([0.8, 0.1, 0.1]), np.array([0.1, 0.7, 0.2])


def checker_texture():
    """8x8 texels: 4x4 blocks, red at the top-left and bottom-right (row 0 = top = v 1)."""
    t = np.zeros((8, 8, 3), np.float32)
    blk = (np.arange(8)[:, None] // 4 + np.arange(8)[None, :] // 4) % 2
    t[blk == 0] = RED
    t[blk == 1] = GREEN
    return t


def textured_quad_scene(textured: bool):
    sc = pp.load_scene({
        "camera": {"origin": [0, 0, -3], "target": [0, 0, 0], "fov": 40, "resolution": [32, 32]},
        "materials": {"wall": {"type": "diffuse", "reflectance": [1, 1, 1]}, "k": {"type": "null"}},
        "shapes": [
            {"type": "triangles", "material": "wall",
             "vertices": [[1, -1, 0], [-1, -1, 0], [-1, 1, 0], [1, 1, 0]], "indices": [[0, 1, 2], [0, 2, 3]],
             "uvs": [[0, 0], [1, 0], [1, 1], [0, 1]]},
            {"type": "quad", "material": "k", "emission": [2, 2, 2],
             "vertices": [[-3, -3, -4], [3, -3, -4], [3, 3, -4], [-3, 3, -4]]},  # behind the camera, facing +z
        ],
        "integrator": {"max_segments": 2},
    })
    if textured:
        sc.textures = [checker_texture()]
        sc.materials[sc.material_index("wall")].texture = 0
    return sc


def test_texture_modulates_reflectance_exactly():
    white = pp.render(textured_quad_scene(False), spp=4, seed=9).image.astype(np.float64)
    tex = pp.render(textured_quad_scene(True), spp=4, seed=9).image.astype(np.float64)
    assert white[4:28, 4:28].min() > 0
    ratio = tex / np.where(white > 0, white, 1)
    # the quad spans about pixels 2..29; uv (0,0) is at vertex (1,-1,0) = image bottom-left (x = +1 is left)
    # interior of each 4x4-texel block (well away from the bilinear blend zones)
    tl, tr = ratio[6:11, 6:11], ratio[6:11, 21:26]
    bl, br = ratio[21:26, 6:11], ratio[21:26, 21:26]
    # texture column 0 (s = 0) is at x = +1, i.e. the image's LEFT side (right = -x for this camera)
    np.testing.assert_allclose(tl, np.broadcast_to(RED, tl.shape), rtol=1e-5)
    np.testing.assert_allclose(br, np.broadcast_to(RED, br.shape), rtol=1e-5)
    np.testing.assert_allclose(tr, np.broadcast_to(GREEN, tr.shape), rtol=1e-5)
    np.testing.assert_allclose(bl, np.broadcast_to(GREEN, bl.shape), rtol=1e-5)


def direct_scene(faces_down):
    light = [[0.5, 2.0, -0.5], [0.5, 2.0, 0.5], [-0.5, 2.0, 0.5], [-0.5, 2.0, -0.5]]
    if not faces_down:
        light = light[::-1]
    return pp.load_scene({
        "camera": {"origin": [0.0, 3.0, -4.0], "target": [0.0, 0.0, 0.0], "fov": 30, "resolution": [24, 24]},
        "materials": {"floor": {"type": "diffuse", "reflectance": [0.6, 0.6, 0.6]}, "k": {"type": "null"}},
        "shapes": [{"type": "quad", "material": "floor",
                    "vertices": [[-50, 0, -50], [-50, 0, 50], [50, 0, 50], [50, 0, -50]]},
                   {"type": "quad", "material": "k", "emission": [3, 2, 1], "vertices": light}],
        "integrator": {"max_segments": 2},
    })


def test_two_sided_emitter_lights_from_its_back():
    from scipy import stats
    down = pp.render(direct_scene(True), spp=32, seed=4)
    up = direct_scene(False)
    assert pp.render(up, spp=2, seed=4).image.max() == 0.0  # one-sided: the floor is dark
    up.tri_two_sided = np.ones(up.n_triangles, bool)
    both = pp.render(up, spp=32, seed=5)
    # the reversed quad is split along the other diagonal, so samples differ: compare within noise
    z = (both.image - down.image) / np.sqrt(both.variance + down.variance)
    assert stats.chi2.sf(float(np.sum(z ** 2)), z.size) > 1e-3
    assert abs(both.image.mean() / down.image.mean() - 1) < 0.01


def test_left_handed_camera_mirrors_the_image(cbox_path):
    sc = pp.load_scene(cbox_path)
    sc.camera.handedness = "left"
    img = pp.render(sc, spp=4, resolution=(64, 64), seed=2).image
    left, right = img[16:48, :6].mean(axis=(0, 1)), img[16:48, -6:].mean(axis=(0, 1))
    assert right[0] > 2 * right[1] and left[1] > 2 * left[0]  # red wall on the right, as pbrt shows it
