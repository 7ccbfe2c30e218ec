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
import warnings
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..scene.types import (CameraDesc, MaterialDesc, Scene, ShapeInfo, MAT_CONDUCTOR, MAT_DIELECTRIC,
                           MAT_DIFFUSE, MAT_MIRROR, MAT_NULL_BSDF)
from ..scene.transform import apply_to_triangles

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_KNOWN_EXT = {"KHR_materials_transmission", "KHR_materials_ior", "KHR_materials_emissive_strength"}
DEFAULT_HEIGHT = 240


class _Reader:
    def __init__(self, path: Path, assets):
        from ..scene.mesh import search_folders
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
        """An sRGB colour texture as HxWx3 float32 linear (row 0 = top), or None with a note."""
        import OpenImageIO as oiio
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
            inp = oiio.ImageInput.open(fn)
            if inp is None:
                self.note(f"{field}: image {src} cannot be decoded ({oiio.geterror()}); the factor alone is used")
                return None
            spec = inp.spec()
            px = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
            fmt = str(spec.format)
            inp.close()
        a = np.asarray(px, np.float64).reshape(spec.height, spec.width, spec.nchannels)
        a = a[:, :, :3] if spec.nchannels >= 3 else np.repeat(a[:, :, :1], 3, axis=2)
        if fmt not in ("float", "half", "double"):
            a = np.where(a <= 0.04045, a / 12.92, np.power((a + 0.055) / 1.055, 2.4))
        return a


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
    from ..scene.loader import _drop_degenerate, _clean_normals
    path = Path(path)
    r = _Reader(path, assets)
    doc = r.doc
    textures_acc = []

    # ---------------------------------------------------------------------------- materials
    materials, mat_emit, mat_two = [], [], []
    for i, m in enumerate(doc.get("materials", [])):
        name = m.get("name") or f"material_{i}"
        if any(x.name == name for x in materials):
            name = f"{name}_{i}"
        pbr = m.get("pbrMetallicRoughness", {})
        ext = m.get("extensions", {})
        for e in ext:
            if e not in _KNOWN_EXT:
                r.note(f"material extension {e}: not supported, ignored")
        base = np.array(pbr.get("baseColorFactor", [1, 1, 1, 1]), np.float64)[:3]
        metallic = float(pbr.get("metallicFactor", 1.0))
        rough = float(pbr.get("roughnessFactor", 1.0))
        trans = float(ext.get("KHR_materials_transmission", {}).get("transmissionFactor", 0.0))
        ior = float(ext.get("KHR_materials_ior", {}).get("ior", 1.5))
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
        tint = tuple(float(c) for c in np.clip(base, 0, 1))
        if trans >= 0.5:
            if 0 < trans < 1:
                r.note("transmissionFactor between 0.5 and 1: imported as a fully transmissive dielectric")
            if ior == 1.0:
                r.note("KHR_materials_ior 1: an invisible interface, imported with ior 1.5")
                ior = 1.5
            if rough > 0:
                r.note("rough transmission: imported as a smooth dielectric")
            md = MaterialDesc(name, MAT_DIELECTRIC, albedo=tint, ior=ior)
        elif metallic >= 0.5:
            if metallic < 1:
                r.note("metallicFactor between 0.5 and 1: imported as a pure conductor")
            if "baseColorTexture" in pbr:
                r.note("baseColorTexture on a metal: not supported, baseColorFactor is used")
            alpha = rough * rough
            if alpha < 1e-3:
                md = MaterialDesc(name, MAT_MIRROR, albedo=tint)
            else:
                f0 = np.clip(base, 0.0, 0.9999)
                k = tuple(float(x) for x in 2 * np.sqrt(f0) / np.sqrt(1 - f0))
                md = MaterialDesc(name, MAT_CONDUCTOR, albedo=(1.0, 1.0, 1.0), alpha=min(alpha, 1.0),
                                  eta=(1.0, 1.0, 1.0), k=k)
        else:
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
                    tex = len(textures_acc)
                    textures_acc.append(np.ascontiguousarray(img * base, np.float32))
            if tex < 0 and not base.any():
                md = MaterialDesc(name, MAT_NULL_BSDF)
            else:
                md = MaterialDesc(name, MAT_DIFFUSE, albedo=tint, texture=tex)
        materials.append(md)
        strength = float(ext.get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0))
        mat_emit.append(tuple(float(c) * strength for c in m.get("emissiveFactor", [0, 0, 0])))
        mat_two.append(bool(m.get("doubleSided", False)))
    default_mat = None

    # -------------------------------------------------------------------------------- nodes
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[doc.get("scene", 0)].get("nodes", [])
    else:
        roots = list(range(len(doc.get("nodes", []))))
    nodes = doc.get("nodes", [])
    pos, nrm, uvs, tmat, temi, two, infos = [], [], [], [], [], [], []
    cams = []       # (camera index, world matrix)
    n_tri = 0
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
        if "camera" in node:
            cams.append((node["camera"], world))
        if "skin" in node or "weights" in node:
            r.note("skins / morph targets: not supported, the rest pose is used")
        if "mesh" not in node:
            continue
        mesh = doc["meshes"][node["mesh"]]
        for pi, prim in enumerate(mesh.get("primitives", [])):
            f = f"meshes[{node['mesh']}].primitives[{pi}]"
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
                continue
            if len(tri) and (tri.min() < 0 or tri.max() >= len(v)):
                raise r.err("index out of range", f + ".indices")
            p = v[tri]
            n = r.accessor(attrs["NORMAL"]).astype(np.float64)[tri] if "NORMAL" in attrs else None
            uv = None
            if "TEXCOORD_0" in attrs:
                uv = r.accessor(attrs["TEXCOORD_0"]).astype(np.float64)[tri]
                uv[..., 1] = 1.0 - uv[..., 1]      # glTF v runs down the image, ours up
            mi = prim.get("material")
            if mi is None:
                if default_mat is None:
                    materials.append(MaterialDesc("default", MAT_DIFFUSE, albedo=(1.0, 1.0, 1.0)))
                    mat_emit.append((0.0, 0.0, 0.0))
                    mat_two.append(False)
                    default_mat = len(materials) - 1
                mi = default_mat
            p, n, uv = apply_to_triangles(world, p, n, uv)
            p32 = p.astype(np.float32)
            keep = _drop_degenerate(p32) if len(p32) else np.zeros(0, bool)
            if not keep.all():
                r.note("degenerate (zero-area) triangles dropped")
                p32 = p32[keep]
                n = None if n is None else n[keep]
                uv = None if uv is None else uv[keep]
            t = len(p32)
            e = mat_emit[mi]
            pos.append(p32)
            nrm.append(np.zeros((t, 3, 3), np.float32) if n is None else _clean_normals(n).astype(np.float32))
            uvs.append(np.zeros((t, 3, 2), np.float32) if uv is None else uv.astype(np.float32))
            tmat.append(np.full(t, mi, np.int32))
            temi.append(np.broadcast_to(np.asarray(e, np.float32), (t, 3)))
            two.append(np.full(t, mat_two[mi] and max(e) > 0, bool))
            nm = mesh.get("name") or node.get("name") or f"mesh_{node['mesh']}"
            infos.append(ShapeInfo(f"{nm}_{pi}" if len(mesh["primitives"]) > 1 else nm, "mesh", n_tri, t,
                                   materials[mi].name, t > 0 and max(e) > 0, str(path)))
            n_tri += t

    def cat(parts, shape, dtype):
        return np.ascontiguousarray(np.concatenate(parts)) if parts else np.zeros(shape, dtype)

    positions = cat(pos, (0, 3, 3), np.float32)
    tri_emission = cat(temi, (0, 3), np.float32).astype(np.float32)
    if not np.any(tri_emission.max(axis=1, initial=0.0) > 0):
        raise r.err("scene has no light: give a material an emissiveFactor (times "
                    "KHR_materials_emissive_strength) > 0", "materials")

    # ------------------------------------------------------------------------------- camera
    cam_list = doc.get("cameras", [])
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
        lo, hi = positions.reshape(-1, 3).min(0), positions.reshape(-1, 3).max(0)
        c, rad = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2 or 1.0
        yfov = math.radians(40.0)
        cam_world = np.eye(4)
        cam_world[:3, 3] = c + np.array([0, 0, rad / math.tan(yfov / 2) * 1.1])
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
    cam = CameraDesc(origin=origin, target=origin + fwd / np.linalg.norm(fwd), up=up / np.linalg.norm(up),
                     fov=math.degrees(yfov), width=width, height=height,
                     handedness="right" if np.linalg.det(a) > 0 else "left")

    scene_warnings = []
    if r.notes:
        lines = [f"  - {m}{f' ({c} times)' if c > 1 else ''}" for m, c in r.notes.items()]
        msg = (f"{r.label}: glTF import: {len(r.notes)} unsupported or approximated "
               f"feature{'s' if len(r.notes) != 1 else ''}:\n" + "\n".join(lines))
        warnings.warn(msg, UserWarning, stacklevel=3)
        scene_warnings.append(msg)
    two_sided = cat(two, (0,), bool)
    return Scene(
        positions=positions, normals=cat(nrm, (0, 3, 3), np.float32), uvs=cat(uvs, (0, 3, 2), np.float32),
        tri_material=cat(tmat, (0,), np.int32), tri_emission=tri_emission,
        spheres=np.zeros((0, 4), np.float32), sphere_material=np.zeros(0, np.int32),
        materials=materials, camera=cam, shapes=infos, textures=textures_acc,
        tri_two_sided=two_sided if two_sided.any() else None, source=str(path), warnings=scene_warnings)

