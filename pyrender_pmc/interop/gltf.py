"""glTF 2.0 (.gltf / .glb) -> `Scene`.

    scene = load_gltf("model.glb", camera=0)        # or pyrender_pmc.load_scene("model.glb")

The file is read here with numpy (buffers, accessors, the node hierarchy) rather than through
``trimesh.load``: trimesh drops the material extensions this importer maps
(KHR_materials_transmission / _ior / _emissive_strength), reads only cameras that are direct
children of the root and needs PIL (not a dependency) for textures. trimesh writes glTF in the
round-trip test. Mapping and the warning texts: docs/formats.md.

Materials (pbrMetallicRoughness):
* transmissionFactor >= 0.5 -> smooth dielectric, ``ior`` (KHR_materials_ior, default 1.5), tint =
  base colour;
* else metallicFactor >= 0.5 -> GGX conductor with alpha = roughnessFactor^2 and the complex IOR
  eta = 1, k = 2 sqrt(F0) / sqrt(1 - F0) whose normal-incidence Fresnel is exactly F0 = base colour
  (pbrt-v4's conversion of a conductor "reflectance"); alpha < 1e-3 -> a mirror tinted by the base colour;
* else diffuse with the base colour (factor x texture); a black, untextured diffuse is our ``null``;
* emissive: emissiveFactor x emissiveStrength (KHR_materials_emissive_strength) makes the triangles
  area lights (one-sided, front face = counter-clockwise winding; two-sided if ``doubleSided``).
"""
from __future__ import annotations

import base64
import json
import math
import os
import struct
import tempfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..imageio import srgb_to_linear
from ..scene.builder import SceneBuilder
from ..scene.conductors import ior_from_reflectance
from ..scene.mesh import search_folders
from ..scene.types import (CameraDesc, MaterialDesc, Scene, MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE,
                           MAT_MIRROR, MAT_NULL_BSDF)
from ..scene.transform import apply_to_triangles
from .images import ImageReadError, read_rgb
from .notes import import_warnings

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_KNOWN_EXT = {"KHR_materials_transmission", "KHR_materials_ior", "KHR_materials_emissive_strength"}
DEFAULT_HEIGHT = 240


class _Reader:
    def __init__(self, path: Path, assets):
        self.path = path
        self.label = str(path)
        self.dir = path.parent if str(path.parent) else Path(".")
        self.folders = [self.dir] + search_folders(assets, (), self.dir)
        self.notes = OrderedDict()
        self.bin = None
        self.doc = self._read()
        self._buffers = {}
        self._acc = {}

    def err(self, msg, field=None):
        return SceneError(msg, file=self.label, field=field)

    def note(self, msg):
        self.notes[msg] = self.notes.get(msg, 0) + 1

    # ------------------------------------------------------------------------------ file
    def _read(self):
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            raise self.err("scene file not found") from None
        except OSError as e:
            raise self.err(f"cannot read scene file: {e}") from None
        if raw[:4] == b"glTF":
            if len(raw) < 20:
                raise self.err("truncated GLB header")
            version, length = struct.unpack_from("<II", raw, 4)
            if version != 2:
                raise self.err(f"GLB version {version} is not supported (glTF 2.0 only)")
            off, js = 12, None
            while off + 8 <= min(length, len(raw)):
                clen, ctype = struct.unpack_from("<II", raw, off)
                chunk = raw[off + 8: off + 8 + clen]
                if ctype == 0x4E4F534A:
                    js = chunk
                elif ctype == 0x004E4942 and self.bin is None:
                    self.bin = chunk
                off += 8 + clen
            if js is None:
                raise self.err("GLB file without a JSON chunk")
            text = js.decode("utf-8")
        else:
            text = raw.decode("utf-8", errors="replace")
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise self.err(f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
        ver = str(doc.get("asset", {}).get("version", ""))
        if not ver.startswith("2"):
            raise self.err(f"asset.version {ver!r}: only glTF 2.0 is supported", "asset.version")
        req = [e for e in doc.get("extensionsRequired", []) if e not in _KNOWN_EXT]
        if req:
            raise self.err(f"required extension(s) not supported: {', '.join(req)}", "extensionsRequired")
        for e in doc.get("extensionsUsed", []):
            if e not in _KNOWN_EXT:
                self.note(f"extension {e}: not supported, ignored")
        return doc

    def _uri_bytes(self, uri: str, field: str) -> bytes:
        if uri.startswith("data:"):
            head, _, data = uri.partition(",")
            if ";base64" not in head:
                raise self.err("data URI is not base64", field)
            return base64.b64decode(data)
        from urllib.parse import unquote
        name = unquote(uri)
        for folder in self.folders:
            f = folder / name
            if f.is_file():
                return f.read_bytes()
        raise self.err(f"file '{name}' not found next to the glTF file (or in the asset folders)", field)

    def buffer(self, i: int) -> bytes:
        if i not in self._buffers:
            b = self.doc["buffers"][i]
            if "uri" in b:
                self._buffers[i] = self._uri_bytes(b["uri"], f"buffers[{i}].uri")
            elif self.bin is not None and i == 0:
                self._buffers[i] = self.bin
            else:
                raise self.err("buffer without uri (and no GLB binary chunk)", f"buffers[{i}]")
        return self._buffers[i]

    def view_bytes(self, i: int):
        v = self.doc["bufferViews"][i]
        data = self.buffer(v["buffer"])
        off = v.get("byteOffset", 0)
        return data, off, v["byteLength"], v.get("byteStride")

    def accessor(self, i: int) -> np.ndarray:
        if i in self._acc:
            return self._acc[i]
        f = f"accessors[{i}]"
        try:
            a = self.doc["accessors"][i]
        except (IndexError, KeyError, TypeError):
            raise self.err(f"accessor {i} does not exist", f) from None
        dt = np.dtype(_COMPONENT[a["componentType"]]).newbyteorder("<")
        nc = _NCOMP[a["type"]]
        count = a["count"]
        if "sparse" in a:
            raise self.err("sparse accessors are not supported", f + ".sparse")
        if "bufferView" not in a:
            out = np.zeros((count, nc), dt)
        else:
            data, voff, vlen, stride = self.view_bytes(a["bufferView"])
            start = voff + a.get("byteOffset", 0)
            row = dt.itemsize * nc
            stride = stride or row
            need = start + stride * (count - 1) + row if count else start
            if need > len(data) or need > voff + vlen:
                raise self.err("accessor reads past the end of its buffer view", f)
            if stride == row:
                out = np.frombuffer(data, dt, count * nc, start).reshape(count, nc)
            else:
                u8 = np.frombuffer(data, np.uint8, len(data) - start, start)
                out = np.lib.stride_tricks.as_strided(u8, (count, row), (stride, 1)).copy().view(dt).reshape(count, nc)
        out = np.array(out)
        if a.get("normalized") and dt.kind in "iu":
            mx = float(np.iinfo(dt).max)
            out = np.maximum(out.astype(np.float64) / mx, -1.0)
        self._acc[i] = out
        return out

    def image(self, tex_index: int, field: str):
        """An sRGB colour texture as HxWx3 float64 linear (row 0 = top), or None with a note."""
        try:
            tex = self.doc["textures"][tex_index]
            src = tex["source"]
            img = self.doc["images"][src]
        except (IndexError, KeyError, TypeError):
            self.note(f"{field}: texture {tex_index} has no image; the factor alone is used")
            return None
        samp = self.doc.get("samplers", [{}])[tex["sampler"]] if "sampler" in tex else {}
        if samp.get("wrapS", 10497) != 10497 or samp.get("wrapT", 10497) != 10497:
            self.note("texture sampler wrap mode other than REPEAT: repeated")
        if "uri" in img and not img["uri"].startswith("data:"):
            data, suffix = self._uri_bytes(img["uri"], f"images[{src}].uri"), Path(img["uri"]).suffix
        elif "uri" in img:
            data = self._uri_bytes(img["uri"], f"images[{src}].uri")
            suffix = ".png" if "png" in img["uri"][:40] else ".jpg"
        else:
            d, off, ln, _ = self.view_bytes(img["bufferView"])
            data = d[off: off + ln]
            suffix = ".png" if img.get("mimeType") == "image/png" else ".jpg"
        with tempfile.TemporaryDirectory() as tmp:
            fn = os.path.join(tmp, "tex" + (suffix or ".png"))
            with open(fn, "wb") as fh:
                fh.write(data)
            try:
                px, is_float = read_rgb(fn)
            except ImageReadError as e:
                self.note(f"{field}: image {src} cannot be decoded ({e}); the factor alone is used")
                return None
        return px.astype(np.float64) if is_float else srgb_to_linear(px)


def _node_matrix(n) -> np.ndarray:
    if "matrix" in n:
        return np.array(n["matrix"], np.float64).reshape(4, 4).T     # column-major
    m = np.eye(4)
    t = n.get("translation", [0, 0, 0])
    x, y, z, w = n.get("rotation", [0, 0, 0, 1])
    s = n.get("scale", [1, 1, 1])
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    m[:3, :3] = r @ np.diag(s)
    m[:3, 3] = t
    return m


def _triangles(mode: int, idx: np.ndarray):
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:        # strip: alternate winding
        k = np.arange(len(idx) - 2)
        t = np.stack([idx[k], idx[k + 1], idx[k + 2]], axis=1)
        odd = (k % 2) == 1
        t[odd] = t[odd][:, [1, 0, 2]]
        return t
    if mode == 6:        # fan
        k = np.arange(1, len(idx) - 1)
        return np.stack([np.full(len(k), idx[0]), idx[k], idx[k + 1]], axis=1)
    return None


def load_gltf(path, assets=None, *, camera=None) -> Scene:
    """Import a glTF 2.0 file; ``camera``: index into the file's ``cameras`` (default: the first
    camera referenced by a node of the scene)."""
    path = Path(path)
    r = _Reader(path, assets)
    builder = SceneBuilder()
    materials = _Materials(r, builder)
    cams = []       # (camera index, world matrix)
    for node, world in _world_nodes(r):
        if "camera" in node:
            cams.append((node["camera"], world))
        if "skin" in node or "weights" in node:
            r.note("skins / morph targets: not supported, the rest pose is used")
        if "mesh" in node:
            _add_mesh(r, builder, materials, node, world)
    if not builder.has_light:
        raise r.err("scene has no light: give a material an emissiveFactor (times "
                    "KHR_materials_emissive_strength) > 0", "materials")
    cam = _camera(r, cams, camera, builder)
    return builder.build(cam, source=str(path), warnings=_import_warnings(r))


# ------------------------------------------------------------------------------------ materials

class _Materials:
    """The file's materials, added to the builder in file order, with each one's emitted radiance
    (emissiveFactor x emissiveStrength) and doubleSided flag; a primitive without a material gets a
    white diffuse "default", added on first use."""

    def __init__(self, r: _Reader, builder: SceneBuilder):
        self.builder = builder
        self.emission, self.double_sided = [], []
        self._default = None
        for i, m in enumerate(r.doc.get("materials", [])):
            strength = float(m.get("extensions", {}).get("KHR_materials_emissive_strength", {})
                              .get("emissiveStrength", 1.0))
            self._add(_material(r, builder, i, m),
                      tuple(float(c) * strength for c in m.get("emissiveFactor", [0, 0, 0])),
                      bool(m.get("doubleSided", False)))

    def _add(self, desc: MaterialDesc, emission: tuple, double_sided: bool) -> int:
        self.emission.append(emission)
        self.double_sided.append(double_sided)
        return self.builder.add_material(desc)

    def of(self, prim) -> int:
        """The material index of a primitive."""
        mi = prim.get("material")
        if mi is not None:
            return mi
        if self._default is None:
            self._default = self._add(MaterialDesc("default", MAT_DIFFUSE, albedo=(1.0, 1.0, 1.0)),
                                      (0.0, 0.0, 0.0), False)
        return self._default


def _material(r: _Reader, builder: SceneBuilder, i: int, m) -> MaterialDesc:
    """materials[i] (pbrMetallicRoughness) -> a dielectric, a conductor / mirror or a diffuse material."""
    name = m.get("name") or f"material_{i}"
    if any(x.name == name for x in builder.materials):
        name = f"{name}_{i}"
    pbr = m.get("pbrMetallicRoughness", {})
    ext = m.get("extensions", {})
    _note_unsupported_material_features(r, m, pbr, ext)
    base = np.array(pbr.get("baseColorFactor", [1, 1, 1, 1]), np.float64)[:3]
    metallic = float(pbr.get("metallicFactor", 1.0))
    rough = float(pbr.get("roughnessFactor", 1.0))
    trans = float(ext.get("KHR_materials_transmission", {}).get("transmissionFactor", 0.0))
    ior = float(ext.get("KHR_materials_ior", {}).get("ior", 1.5))
    tint = tuple(float(c) for c in np.clip(base, 0, 1))
    if trans >= 0.5:
        return _dielectric(r, name, tint, trans, ior, rough)
    if metallic >= 0.5:
        return _metal(r, name, pbr, base, tint, metallic, rough)
    return _diffuse(r, builder, i, name, pbr, base, tint, metallic)


def _note_unsupported_material_features(r: _Reader, m, pbr, ext):
    for e in ext:
        if e not in _KNOWN_EXT:
            r.note(f"material extension {e}: not supported, ignored")
    for key in ("metallicRoughnessTexture",):
        if key in pbr:
            r.note(f"{key}: not supported, the factors are used")
    for key in ("normalTexture", "occlusionTexture", "emissiveTexture"):
        if key in m:
            r.note(f"{key}: not supported, ignored")
    if m.get("alphaMode", "OPAQUE") != "OPAQUE" or (len(pbr.get("baseColorFactor", [])) == 4
                                                     and pbr["baseColorFactor"][3] < 1):
        r.note("alpha (alphaMode / base colour alpha): not supported, surfaces are opaque")
    if "KHR_materials_transmission" in ext and "transmissionTexture" in ext["KHR_materials_transmission"]:
        r.note("transmissionTexture: not supported, transmissionFactor is used")


def _dielectric(r: _Reader, name, tint, trans: float, ior: float, rough: float) -> MaterialDesc:
    """transmissionFactor >= 0.5: a smooth dielectric tinted by the base colour."""
    if 0 < trans < 1:
        r.note("transmissionFactor between 0.5 and 1: imported as a fully transmissive dielectric")
    if ior == 1.0:
        r.note("KHR_materials_ior 1: an invisible interface, imported with ior 1.5")
        ior = 1.5
    if rough > 0:
        r.note("rough transmission: imported as a smooth dielectric")
    return MaterialDesc(name, MAT_DIELECTRIC, albedo=tint, ior=ior)


def _metal(r: _Reader, name, pbr, base, tint, metallic: float, rough: float) -> MaterialDesc:
    """metallicFactor >= 0.5: a GGX conductor whose F0 is the base colour (a mirror when smooth)."""
    if metallic < 1:
        r.note("metallicFactor between 0.5 and 1: imported as a pure conductor")
    if "baseColorTexture" in pbr:
        r.note("baseColorTexture on a metal: not supported, baseColorFactor is used")
    alpha = rough * rough
    if alpha < 1e-3:
        return MaterialDesc(name, MAT_MIRROR, albedo=tint)
    eta, k = ior_from_reflectance(base)
    return MaterialDesc(name, MAT_CONDUCTOR, albedo=(1.0, 1.0, 1.0), alpha=min(alpha, 1.0), eta=eta, k=k)


def _diffuse(r: _Reader, builder: SceneBuilder, i: int, name, pbr, base, tint, metallic: float) -> MaterialDesc:
    """A diffuse material with the base colour (factor x texture); black and untextured: ``null``."""
    if metallic > 0:
        r.note("metallicFactor between 0 and 0.5: imported as diffuse")
    tex = -1
    if "baseColorTexture" in pbr:
        bt = pbr["baseColorTexture"]
        if bt.get("texCoord", 0) != 0:
            r.note("baseColorTexture with texCoord != 0: TEXCOORD_0 is used")
        if "extensions" in bt:
            r.note("texture transform extensions: not supported, ignored")
        img = r.image(bt.get("index", -1), f"materials[{i}].baseColorTexture")
        if img is not None:
            tex = builder.add_texture(np.ascontiguousarray(img * base, np.float32))
    if tex < 0 and not base.any():
        return MaterialDesc(name, MAT_NULL_BSDF)
    return MaterialDesc(name, MAT_DIFFUSE, albedo=tint, texture=tex)


# ---------------------------------------------------------------------------------------- nodes

def _world_nodes(r: _Reader):
    """(node, world matrix) of every node of the scene, depth first in the file's order."""
    doc = r.doc
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        roots = list(range(len(doc.get("nodes", []))))
    nodes = doc.get("nodes", [])
    stack = [(i, np.eye(4)) for i in reversed(roots)]
    visited = 0
    while stack:
        ni, parent = stack.pop()
        visited += 1
        if visited > 100000:
            raise r.err("node hierarchy has a cycle", "nodes")
        node = nodes[ni]
        world = parent @ _node_matrix(node)
        for c in reversed(node.get("children", [])):
            stack.append((c, world))
        yield node, world


def _add_mesh(r: _Reader, builder: SceneBuilder, materials: _Materials, node, world: np.ndarray):
    """Add each triangle primitive of the node's mesh, in world space, as one shape."""
    mesh = r.doc["meshes"][node["mesh"]]
    for pi, prim in enumerate(mesh.get("primitives", [])):
        tris = _primitive_triangles(r, prim, f"meshes[{node['mesh']}].primitives[{pi}]")
        if tris is None:
            continue
        mi = materials.of(prim)
        p, n, uv = apply_to_triangles(world, *tris)
        e = materials.emission[mi]
        nm = mesh.get("name") or node.get("name") or f"mesh_{node['mesh']}"
        dropped = builder.add_triangles(p.astype(np.float32), n, uv, mi,
                                        name=f"{nm}_{pi}" if len(mesh["primitives"]) > 1 else nm, kind="mesh",
                                        emission=e, two_sided=materials.double_sided[mi], source=r.label)
        if dropped:
            r.note("degenerate (zero-area) triangles dropped")


def _primitive_triangles(r: _Reader, prim, f: str):
    """(positions, normals or None, uvs or None) per triangle corner, in the node's space; None (noted)
    for a points / lines primitive."""
    attrs = prim.get("attributes", {})
    if "POSITION" not in attrs:
        raise r.err("primitive without POSITION", f + ".attributes")
    if prim.get("targets"):
        r.note("morph targets: not supported, ignored")
    v = r.accessor(attrs["POSITION"]).astype(np.float64)
    idx = (r.accessor(prim["indices"]).reshape(-1).astype(np.int64) if "indices" in prim
           else np.arange(len(v)))
    tri = _triangles(prim.get("mode", 4), idx)
    if tri is None:
        r.note("points / lines primitives: skipped")
        return None
    if len(tri) and (tri.min() < 0 or tri.max() >= len(v)):
        raise r.err("index out of range", f + ".indices")
    n = r.accessor(attrs["NORMAL"]).astype(np.float64)[tri] if "NORMAL" in attrs else None
    uv = None
    if "TEXCOORD_0" in attrs:
        uv = r.accessor(attrs["TEXCOORD_0"]).astype(np.float64)[tri]
        uv[..., 1] = 1.0 - uv[..., 1]      # glTF v runs down the image, ours up
    return v[tri], n, uv


# --------------------------------------------------------------------------------------- camera

def _camera(r: _Reader, cams, camera, builder: SceneBuilder) -> CameraDesc:
    """The chosen (or the first) camera of the scene's nodes; without one, a default camera that
    looks down -z at the whole scene. The image is DEFAULT_HEIGHT pixels high."""
    cam_list = r.doc.get("cameras", [])
    if camera is not None:
        if not isinstance(camera, int) or not 0 <= camera < len(cam_list):
            raise r.err(f"camera={camera!r}: the file has {len(cam_list)} camera(s)", "cameras")
        hits = [w for ci, w in cams if ci == camera]
        if not hits:
            raise r.err(f"camera {camera} is not attached to a node of the scene", "cameras")
        cam_index, cam_world = camera, hits[0]
    elif cams:
        cam_index, cam_world = cams[0]
    else:
        cam_index, cam_world = None, None
    if cam_index is None:
        yfov = math.radians(40.0)
        cam_world = _default_camera_world(builder, yfov)
        r.note("no camera in the file: a default camera looks down -z at the whole scene (40 deg)")
        aspect = 4 / 3
    else:
        cd = cam_list[cam_index]
        if cd.get("type") != "perspective":
            raise r.err(f"camera {cam_index}: type {cd.get('type')!r} is not supported (perspective only)",
                        f"cameras[{cam_index}].type")
        yfov = float(cd["perspective"]["yfov"])
        aspect = cd["perspective"].get("aspectRatio")
        aspect = float(aspect) if aspect else 4 / 3
    height = DEFAULT_HEIGHT
    width = max(1, int(round(height * aspect)))
    a = cam_world[:3, :3]
    fwd, up = a @ np.array([0, 0, -1.0]), a @ np.array([0, 1.0, 0])
    origin = cam_world[:3, 3].copy()
    return CameraDesc(origin=origin, target=origin + fwd / np.linalg.norm(fwd), up=up / np.linalg.norm(up),
                      fov=math.degrees(yfov), width=width, height=height,
                      handedness="right" if np.linalg.det(a) > 0 else "left")


def _default_camera_world(builder: SceneBuilder, yfov: float) -> np.ndarray:
    """Camera-to-world of a camera on +z of the scene's bounding box, far enough to see all of it."""
    lo, hi = builder.bounds()
    c, rad = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2 or 1.0
    cam_world = np.eye(4)
    cam_world[:3, 3] = c + np.array([0, 0, rad / math.tan(yfov / 2) * 1.1])
    return cam_world


def _import_warnings(r: _Reader) -> list:
    """The one UserWarning listing every note, as the Scene's ``warnings``."""
    lines = [f"  - {m}{f' ({c} times)' if c > 1 else ''}" for m, c in r.notes.items()]
    return import_warnings(r.label, "glTF", lines, stacklevel=4)
