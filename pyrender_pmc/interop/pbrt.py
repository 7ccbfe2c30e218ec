"""pbrt-v4 scene files (the subset Benedikt Bitterli's scenes use) -> `Scene`.

    scene = load_pbrt("veach-ajar/veach-ajar.pbrt")          # or pyrender_pmc.load_scene(...)

What is supported, what is approximated and the warning text for the rest: docs/formats.md.
Everything that is not imported exactly is listed in ONE UserWarning (also `Scene.warnings[0]`);
nothing is dropped silently. Syntax errors raise SceneError naming the file, the line and the token.

Conventions replicated from pbrt-v4:

* The camera is left-handed (camera space looks down +z, +y up, image right = +x): the imported
  camera gets ``CameraDesc.handedness = "left"`` (or "right" when the camera-to-world transform is a
  mirror), so the image is not mirrored relative to pbrt's.
* ``fov`` is on the shorter image axis (ours is vertical: converted).
* ``maxdepth`` (default 5) counts bounces: ``max_segments = maxdepth + 1``.
* Triangle geometric normal = (p1 - p0) x (p2 - p0), flipped when ``ReverseOrientation`` XOR the
  transform swaps handedness; with per-vertex normals ``N`` (negated by ReverseOrientation) the
  geometric normal is turned to their side instead (pbrt's "orientation is authoritative"). Our
  triangles are re-wound so that our geometric normal is that normal: area lights emit on its side,
  and a dielectric's outside is on its side.
* Conductor roughness: ``remaproughness`` true (default) -> alpha = sqrt(roughness), else alpha =
  roughness; alpha < 1e-3 is "effectively smooth" -> a mirror tinted with the normal-incidence Fresnel.
"""
from __future__ import annotations

import math
import os
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ..errors import SceneError
from ..imageio import srgb_to_linear
from ..scene.builder import SceneBuilder
from ..scene.conductors import METAL_IOR, ior_from_reflectance, normal_incidence_reflectance
from ..scene.mesh import load_mesh, search_folders
from ..scene.types import CameraDesc, MaterialDesc, Scene, MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_MIRROR
from ..scene.validate import Ctx
from ..scene.transform import rotate as _rotate, apply_points, apply_normals, similarity_scale
from .images import ImageReadError, read_rgb
from .notes import import_warnings
from .pbrt_tokenizer import Token, Source, tokenize

# ------------------------------------------------------------------------------------ spectra

# pbrt-v4's named metal spectra as RGB complex IOR (scene/conductors.py)
NAMED_SPECTRA = {}
for _m, (_eta, _k) in METAL_IOR.items():
    NAMED_SPECTRA[f"metal-{_m}-eta"] = _eta
    NAMED_SPECTRA[f"metal-{_m}-k"] = _k
# glasses: the index at the d line (587.6 nm), grey
for _g, _n in {"BK7": 1.5168, "BAF10": 1.6700, "FK51A": 1.4866, "LASF9": 1.8503, "F5": 1.6034,
               "F10": 1.7283, "F11": 1.7847}.items():
    NAMED_SPECTRA[f"glass-{_g}"] = (_n, _n, _n)
# illuminants: white (pbrt normalises an emission spectrum to 1 nit)
for _i in ("stdillum-D65", "stdillum-D50", "stdillum-A", "stdillum-F1", "stdillum-F2", "stdillum-F3",
           "stdillum-F4", "stdillum-F5", "stdillum-F6", "stdillum-F7", "stdillum-F8", "stdillum-F9",
           "stdillum-F10", "stdillum-F11", "stdillum-F12", "illum-acesD60"):
    NAMED_SPECTRA[_i] = (1.0, 1.0, 1.0)

# Wavelengths (nm) at which a sampled spectrum is evaluated to give R, G, B (approximation).
RGB_WAVELENGTHS = (610.0, 550.0, 465.0)


def _sampled_to_rgb(lam: np.ndarray, val: np.ndarray) -> tuple:
    order = np.argsort(lam)
    return tuple(float(v) for v in np.interp(RGB_WAVELENGTHS, lam[order], val[order]))


def _blackbody_rgb(T: float) -> tuple:
    """Planck's law at RGB_WAVELENGTHS, normalised to luminance 1 (pbrt normalises emission to 1 nit)."""
    c, h, kb = 299792458.0, 6.62606957e-34, 1.3806488e-23
    lam = np.array(RGB_WAVELENGTHS) * 1e-9
    le = (2 * h * c * c) / (lam ** 5 * (np.exp((h * c) / (lam * kb * T)) - 1))
    rgb = le / (0.2126 * le[0] + 0.7152 * le[1] + 0.0722 * le[2])
    return tuple(float(x) for x in rgb)


# --------------------------------------------------------------------------------- parameters

_TYPE_ALIASES = {"point": "point3", "vector": "vector3", "normal": "normal3", "color": "rgb"}
_PARAM_TYPES = {"integer", "float", "point2", "vector2", "point3", "vector3", "normal3", "rgb", "spectrum",
                "blackbody", "string", "bool", "texture"}
_ARITY = {"point2": 2, "vector2": 2, "point3": 3, "vector3": 3, "normal3": 3, "rgb": 3}


@dataclass
class Param:
    type: str
    name: str
    values: object        # float ndarray, or list of str/bool
    pos: int
    src: Source
    used: bool = False

    @property
    def decl(self) -> str:
        return f'"{self.type} {self.name}"'


class Params:
    def __init__(self, directive: str, items):
        self.directive = directive
        self.items = OrderedDict((p.name, p) for p in items)

    def __contains__(self, name):
        return name in self.items

    def get(self, name) -> Optional[Param]:
        p = self.items.get(name)
        if p is not None:
            p.used = True
        return p

    def unused(self):
        return [p for p in self.items.values() if not p.used]

    # typed getters ------------------------------------------------------------------------
    def _err(self, p: Param, msg: str):
        return p.src.error(p.pos, f"{self.directive}: parameter {p.decl}: {msg}", p.decl)

    def nums(self, p: Param, multiple: int = 1, exact: Optional[int] = None) -> np.ndarray:
        v = p.values
        if not isinstance(v, np.ndarray):
            raise self._err(p, f"expected numbers, got {v!r}")
        if exact is not None and v.size != exact:
            raise self._err(p, f"expected {exact} value{'s' if exact != 1 else ''}, got {v.size}")
        if v.size % multiple:
            raise self._err(p, f"expected a multiple of {multiple} values, got {v.size}")
        if not np.isfinite(v).all():
            raise self._err(p, "values must be finite")
        return v

    def float(self, name, default=None, types=("float",)):
        p = self.get(name)
        if p is None:
            return default
        if p.type not in types:
            raise self._err(p, f"expected type {' or '.join(types)}")
        return float(self.nums(p, exact=1)[0])

    def int(self, name, default=None):
        p = self.get(name)
        if p is None:
            return default
        if p.type != "integer":
            raise self._err(p, "expected type integer")
        v = self.nums(p, exact=1)[0]
        if v != round(v):
            raise self._err(p, f"expected an integer, got {v:g}")
        return int(v)

    def ints(self, name, multiple=1):
        p = self.get(name)
        if p is None:
            return None
        if p.type != "integer":
            raise self._err(p, "expected type integer")
        v = self.nums(p, multiple=multiple)
        if not np.all(v == np.round(v)):
            raise self._err(p, "expected integers")
        return v.astype(np.int64), p

    def points(self, name, types, n):
        p = self.get(name)
        if p is None:
            return None
        if p.type not in types:
            raise self._err(p, f"expected type {' or '.join(types)}")
        return self.nums(p, multiple=n).reshape(-1, n), p

    def string(self, name, default=None):
        p = self.get(name)
        if p is None:
            return default
        if p.type not in ("string", "texture"):
            raise self._err(p, "expected type string")
        v = p.values
        if not isinstance(v, list) or len(v) != 1 or not isinstance(v[0], str):
            raise self._err(p, f"expected one quoted string, got {_show(v)}")
        return v[0]

    def bool(self, name, default=None):
        p = self.get(name)
        if p is None:
            return default
        if p.type != "bool":
            raise self._err(p, "expected type bool")
        v = p.values
        if isinstance(v, list) and len(v) == 1:
            x = v[0]
            if isinstance(x, bool):
                return x
            if x in ("true", "false"):
                return x == "true"
        raise self._err(p, f"expected true or false, got {_show(v)}")


def _show(v):
    if isinstance(v, np.ndarray):
        v = v.tolist()
    s = repr(v)
    return s if len(s) < 60 else s[:57] + "..."


# ------------------------------------------------------------------------------------- state

@dataclass
class GState:
    ctm: np.ndarray = field(default_factory=lambda: np.eye(4))
    ro: bool = False
    material: Optional[int] = None      # index into _Importer.materials (None = pbrt's default)
    area: Optional[tuple] = None        # (rgb radiance, two_sided)

    def copy(self):
        return GState(self.ctm.copy(), self.ro, self.material, self.area)


# directive -> positional arguments: "s" a string, an int n = that many numbers, "s?" optional string
_DIRECTIVES = {
    "LookAt": (9,), "Translate": (3,), "Scale": (3,), "Rotate": (4,), "Transform": (16,),
    "ConcatTransform": (16,), "Identity": (), "CoordinateSystem": ("s",), "CoordSysTransform": ("s",),
    "ReverseOrientation": (), "AttributeBegin": (), "AttributeEnd": (), "TransformBegin": (),
    "TransformEnd": (), "WorldBegin": (), "WorldEnd": (), "ObjectBegin": ("s",), "ObjectEnd": (),
    "ObjectInstance": ("s",), "Camera": ("s",), "Film": ("s",), "Integrator": ("s",), "Sampler": ("s",),
    "PixelFilter": ("s",), "Accelerator": ("s",), "ColorSpace": ("s",), "Option": (),
    "Material": ("s",), "MakeNamedMaterial": ("s",), "NamedMaterial": ("s",), "Texture": ("s", "s", "s"),
    "Shape": ("s",), "AreaLightSource": ("s",), "LightSource": ("s",), "MakeNamedMedium": ("s",),
    "MediumInterface": ("s", "s?"), "Attribute": ("s",), "Include": ("s",), "Import": ("s",),
    "ActiveTransform": ("w",), "TransformTimes": (2,),
}
_NO_PARAMS = {"LookAt", "Translate", "Scale", "Rotate", "Transform", "ConcatTransform", "Identity",
              "CoordinateSystem", "CoordSysTransform", "ReverseOrientation", "AttributeBegin",
              "AttributeEnd", "TransformBegin", "TransformEnd", "WorldBegin", "WorldEnd", "ObjectBegin",
              "ObjectEnd", "ObjectInstance", "NamedMaterial", "MediumInterface", "Include", "Import",
              "ActiveTransform", "TransformTimes", "ColorSpace"}


# rendering options: only before WorldBegin
_RENDERING_OPTIONS = {"Camera", "Film", "Integrator", "Sampler", "PixelFilter", "Accelerator", "ColorSpace",
                      "Option"}
# directives that are noted and ignored, with the reason
_IGNORED_DIRECTIVES = {
    "Sampler": "the renderer uses its own sampler",
    "PixelFilter": "the film uses a box filter of one pixel",
    "Accelerator": "the renderer builds its own BVH",
    "ColorSpace": "colours are taken as linear sRGB",
    "Option": "ignored", "Attribute": "ignored",
    "ActiveTransform": "no motion blur", "TransformTimes": "no motion blur",
}


@dataclass
class _ShapeRec:
    """A shape as defined (kept for object instancing)."""
    kind: str
    params: Params
    state: GState
    src: Source
    pos: int


class _Importer:
    def __init__(self, main: Path, assets=None):
        self.main = main
        self.label = str(main)
        self.folders = search_folders(assets, (), main.parent if str(main.parent) else Path("."))
        self.notes = OrderedDict()          # message -> [location, count]
        self.state = GState()
        self.stack = []
        self.in_world = False
        self.named_cs = {}
        self.camera = None                  # (ctm, params, src, pos)
        self.film = (1280, 720)
        self.maxdepth = 5
        self.mat_uvmap = {}                 # material index -> (su, sv, du, dv)
        self.named_materials = {}
        self.default_material = None
        self.tex_named = {}                 # name -> ("image", index, mapping) | ("const", rgb)
        self.tex_cache = {}
        self.mesh_cache = {}
        self.objects = {}
        self.current_object = None
        self.include_depth = 0
        self.builder = SceneBuilder()       # the output: materials, textures, shapes
        self.n_shapes = 0
        self.dropped = [0, 0, ""]           # triangles, shapes, first location

    # -------------------------------------------------------------------------------- notes
    def note(self, src: Optional[Source], pos: int, msg: str):
        loc = f"{Path(src.label).name}:{src.line(pos)}" if src is not None else ""
        if msg in self.notes:
            self.notes[msg][1] += 1
        else:
            self.notes[msg] = [loc, 1]

    def unused(self, params: Params, what: str):
        for p in params.unused():
            self.note(p.src, p.pos, f"{what} parameter {p.decl}: not supported, ignored")

    # ---------------------------------------------------------------------------- file paths
    def resolve(self, name: str, src: Source, pos: int, what: str, required=True) -> Optional[Path]:
        p = Path(name).expanduser()
        if p.is_absolute():
            if p.is_file():
                return p
            cands = []
        else:
            cands = [Path(src.label).parent, self.main.parent] + list(self.folders)
            seen = set()
            for c in cands:
                f = c / p
                key = os.path.abspath(f)
                if key in seen:
                    continue
                seen.add(key)
                if f.is_file():
                    return f
        if not required:
            return None
        listing = "".join(f"\n  {os.path.abspath(c)}" for c in dict.fromkeys(cands))
        raise src.error(pos, f"{what} '{name}' not found; searched:{listing}\nhint: set "
                             "PYRENDER_PMC_ASSETS or pass assets=... to add folders", name)

    # --------------------------------------------------------------------------------- parse
    def parse_file(self, path: Path, label: str):
        """Tokenize a file and apply its directives in order (Include / Import recurse here)."""
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except FileNotFoundError:
            raise SceneError("scene file not found", file=label) from None
        except OSError as e:
            raise SceneError(f"cannot read scene file: {e}", file=label) from None
        src, toks = tokenize(text, label)
        i, n = 0, len(toks)
        while i < n:
            t = toks[i]
            if t.kind != "word":
                raise src.error(t.pos, "expected a directive (like Shape, Material, LookAt)",
                                t.value if t.kind == "string" else _show(t.value))
            name = t.value
            if name not in _DIRECTIVES:
                raise src.error(t.pos, f"unknown directive '{name}'", name)
            args, i = self._arguments(src, toks, i + 1, name, t)
            params = []
            if name == "Option" or name not in _NO_PARAMS:
                while i < n and toks[i].kind == "string":
                    params.append(self._parameter(src, toks, i, name))
                    i += 2
            self.directive(name, args, Params(name, params), src, t.pos)

    def _arguments(self, src, toks, i, name, t):
        """The positional arguments of directive ``name`` (token ``t``) from token i on, as its
        _DIRECTIVES entry says; returns (args, index of the next token)."""
        n = len(toks)
        args = []
        for spec in _DIRECTIVES[name]:
            if spec in ("s", "s?"):
                if i < n and toks[i].kind == "string":
                    args.append(toks[i].value)
                    i += 1
                elif i < n and toks[i].kind == "array" and isinstance(toks[i].value, list) \
                        and len(toks[i].value) == 1 and isinstance(toks[i].value[0], str):
                    args.append(toks[i].value[0])
                    i += 1
                elif spec == "s":
                    got = toks[i] if i < n else None
                    raise src.error(got.pos if got else t.pos, f"{name}: expected a quoted string argument",
                                    _tokstr(got) if got else name)
            elif spec == "w":
                if i < n and toks[i].kind == "word":
                    args.append(toks[i].value)
                    i += 1
                else:
                    raise src.error(t.pos, f"{name}: expected a word argument", name)
            else:
                vals, i = self._numbers(src, toks, i, spec, name, t)
                args.append(vals)
        return args, i

    def _parameter(self, src, toks, i, name) -> Param:
        """The parameter whose declaration ("type name") is token i and whose value is token i + 1."""
        decl = toks[i]
        parts = decl.value.split()
        if len(parts) != 2:
            raise src.error(decl.pos, f"{name}: expected a parameter declaration \"type name\"", decl.value)
        ptype = _TYPE_ALIASES.get(parts[0], parts[0])
        if ptype not in _PARAM_TYPES:
            raise src.error(decl.pos, f"{name}: unknown parameter type '{parts[0]}'", decl.value)
        if i + 1 >= len(toks):
            raise src.error(decl.pos, f"{name}: parameter \"{decl.value}\" has no value", decl.value)
        v = toks[i + 1]
        if v.kind == "array":
            vals = v.value
        elif v.kind == "string":
            vals = [v.value]
        elif v.value in ("true", "false"):
            vals = [v.value]
        else:
            try:
                vals = np.array([float(v.value)])
            except ValueError:
                raise src.error(v.pos, f"{name}: parameter \"{decl.value}\": expected a value", v.value) from None
        if ptype in ("string", "texture", "bool") and isinstance(vals, np.ndarray) and vals.size:
            raise src.error(v.pos, f"{name}: parameter \"{decl.value}\": expected "
                            f"{'true/false' if ptype == 'bool' else 'a quoted string'}", _tokstr(v))
        if isinstance(vals, list) and ptype in ("string", "texture"):
            if any(not isinstance(x, str) for x in vals):
                raise src.error(v.pos, f"{name}: parameter \"{decl.value}\": expected quoted strings", _tokstr(v))
        return Param(ptype, parts[1], vals, decl.pos, src)

    def _numbers(self, src, toks, i, count, name, t):
        vals = []
        n = len(toks)
        while len(vals) < count and i < n:
            tk = toks[i]
            if tk.kind == "array":
                if not isinstance(tk.value, np.ndarray):
                    raise src.error(tk.pos, f"{name}: expected numbers", _tokstr(tk))
                vals.extend(tk.value.tolist())
                i += 1
            elif tk.kind == "word":
                try:
                    vals.append(float(tk.value))
                except ValueError:
                    break
                i += 1
            else:
                break
        if len(vals) != count:
            raise src.error(t.pos, f"{name} expects {count} numbers, got {len(vals)}", name)
        return np.array(vals, dtype=np.float64), i

    # ------------------------------------------------------------------------------ directives
    def directive(self, name, args, params: Params, src: Source, pos: int):
        """Apply one parsed directive: its handler in DIRECTIVE_HANDLERS. The rendering options
        (Camera, Film, ...) are refused inside the world block."""
        if name in _RENDERING_OPTIONS and self.in_world:
            raise src.error(pos, f"{name} is not allowed inside the world block (after WorldBegin)", name)
        self.DIRECTIVE_HANDLERS[name](self, name, args, params, src, pos)

    # transforms: each multiplies the current transformation matrix (CTM) on the right, like pbrt
    def _on_translate(self, name, args, params, src, pos):
        m = np.eye(4)
        m[:3, 3] = args[0]
        self.state.ctm = self.state.ctm @ m

    def _on_scale(self, name, args, params, src, pos):
        a = args[0]
        self.state.ctm = self.state.ctm @ np.diag([a[0], a[1], a[2], 1.0])

    def _on_rotate(self, name, args, params, src, pos):
        a = args[0]
        axis = a[1:]
        if np.linalg.norm(axis) == 0:
            raise src.error(pos, "Rotate: the axis is zero", name)
        self.state.ctm = self.state.ctm @ _rotate(axis, a[0])

    def _on_look_at(self, name, args, params, src, pos):
        a = args[0]
        self.state.ctm = self.state.ctm @ _look_at(src, pos, a[:3], a[3:6], a[6:9])

    def _on_transform(self, name, args, params, src, pos):
        self.state.ctm = args[0].reshape(4, 4).T.copy()

    def _on_concat_transform(self, name, args, params, src, pos):
        self.state.ctm = self.state.ctm @ args[0].reshape(4, 4).T

    def _on_identity(self, name, args, params, src, pos):
        self.state.ctm = np.eye(4)

    def _on_coordinate_system(self, name, args, params, src, pos):
        self.named_cs[args[0]] = self.state.ctm.copy()

    def _on_coord_sys_transform(self, name, args, params, src, pos):
        if args[0] not in self.named_cs:
            self.note(src, pos, f'CoordSysTransform "{args[0]}": unknown coordinate system, ignored')
        else:
            self.state.ctm = self.named_cs[args[0]].copy()

    def _on_reverse_orientation(self, name, args, params, src, pos):
        self.state.ro = not self.state.ro

    # blocks
    def _on_block_begin(self, name, args, params, src, pos):
        """AttributeBegin / TransformBegin: save the graphics state."""
        self.stack.append((name, self.state.copy()))

    def _on_block_end(self, name, args, params, src, pos):
        """AttributeEnd restores the saved graphics state, TransformEnd only its transform."""
        if not self.stack:
            raise src.error(pos, f"{name} without a matching {name.replace('End', 'Begin')}", name)
        kind, saved = self.stack.pop()
        if name == "TransformEnd":
            self.state.ctm = saved.ctm
        else:
            self.state = saved

    def _on_world_begin(self, name, args, params, src, pos):
        if self.in_world:
            raise src.error(pos, "WorldBegin inside the world block", name)
        self.in_world = True
        self.state.ctm = np.eye(4)
        self.named_cs["world"] = np.eye(4)

    def _on_world_end(self, name, args, params, src, pos):
        pass

    # rendering options (before WorldBegin)
    def _on_camera(self, name, args, params, src, pos):
        if args[0] not in ("perspective",):
            raise src.error(pos, f'Camera "{args[0]}" is not supported (only "perspective")', args[0])
        self.camera = (self.state.ctm.copy(), params.float("fov", 90.0), src, pos)
        self.named_cs["camera"] = np.linalg.inv(self.state.ctm)
        for k in ("lensradius", "focaldistance"):
            v = params.float(k)
            if v is not None and (k == "focaldistance" or v > 0):
                self.note(src, pos, f'Camera parameter "float {k}": depth of field is not supported, ignored '
                                    '(pinhole camera)')
        self.unused(params, 'Camera "perspective"')

    def _on_film(self, name, args, params, src, pos):
        xr, yr = params.int("xresolution", 1280), params.int("yresolution", 720)
        if xr <= 0 or yr <= 0:
            raise src.error(pos, f"Film: image size must be positive, got {xr}x{yr}", name)
        self.film = (xr, yr)
        params.get("filename")          # the output file is chosen at render time (documented)
        if args[0] not in ("rgb", "gbuffer", "spectral"):
            self.note(src, pos, f'Film "{args[0]}": unknown film type, treated as "rgb"')
        self.unused(params, f'Film "{args[0]}"')

    def _on_integrator(self, name, args, params, src, pos):
        md = params.int("maxdepth", 5)
        if md < 0:
            raise src.error(pos, f"Integrator: maxdepth must be >= 0, got {md}", "maxdepth")
        self.maxdepth = md
        if args[0] != "path":
            self.note(src, pos, f'Integrator "{args[0]}": the method is chosen at render time; only '
                                '"maxdepth" is used (max_segments = maxdepth + 1)')
        self.unused(params, f'Integrator "{args[0]}"')

    def _on_ignored(self, name, args, params, src, pos):
        """Sampler, PixelFilter, ... (_IGNORED_DIRECTIVES): noted with the reason, otherwise ignored."""
        arg = f' "{args[0]}"' if args and isinstance(args[0], str) else ""
        self.note(src, pos, f"{name}{arg}: not supported, ignored ({_IGNORED_DIRECTIVES[name]})")

    def _on_medium(self, name, args, params, src, pos):
        self.note(src, pos, f"{name}: participating media are not supported; rendered without them")

    def _on_include(self, name, args, params, src, pos):
        """Include / Import: parse the named file here (its relative names resolve from its own folder)."""
        if self.include_depth > 32:
            raise src.error(pos, f"{name}: nested too deeply (recursive include?)", args[0])
        f = self.resolve(args[0], src, pos, f"{name} file")
        self.include_depth += 1
        self.parse_file(f, str(f))
        self.include_depth -= 1

    # materials, textures, lights
    def _on_texture(self, name, args, params, src, pos):
        self.texture(args, params, src, pos)

    def _on_material(self, name, args, params, src, pos):
        self.state.material = self.material(args[0], params, src, pos,
                                            f"{args[0]}#{len(self.builder.materials)}")

    def _on_make_named_material(self, name, args, params, src, pos):
        mname = args[0]
        mtype = params.string("type")
        if mtype is None:
            raise src.error(pos, f'MakeNamedMaterial "{mname}": required parameter "string type" is missing',
                            mname)
        if mname in self.named_materials:
            self.note(src, pos, f'MakeNamedMaterial "{mname}": redefined, the last definition is used')
        self.named_materials[mname] = self.material(mtype, params, src, pos, mname)

    def _on_named_material(self, name, args, params, src, pos):
        if args[0] not in self.named_materials:
            raise src.error(pos, f"NamedMaterial: unknown material '{args[0]}' (defined: "
                                 f"{', '.join(self.named_materials) or 'none'})", args[0])
        self.state.material = self.named_materials[args[0]]

    def _on_area_light_source(self, name, args, params, src, pos):
        self.area_light(args[0], params, src, pos)

    def _on_light_source(self, name, args, params, src, pos):
        if args[0] == "infinite":
            raise src.error(pos, 'LightSource "infinite" (an environment light) is not supported: '
                                 'the renderer has only area lights; remove it or replace it with '
                                 'emitting geometry', args[0])
        self.note(src, pos, f'LightSource "{args[0]}": only area lights are supported; this light is '
                            'ignored')

    # shapes and object instancing
    def _on_object_begin(self, name, args, params, src, pos):
        if self.current_object is not None:
            raise src.error(pos, "ObjectBegin inside ObjectBegin", args[0])
        self.stack.append(("ObjectBegin", self.state.copy()))
        self.current_object = args[0]
        self.objects[args[0]] = []

    def _on_object_end(self, name, args, params, src, pos):
        if self.current_object is None:
            raise src.error(pos, "ObjectEnd without ObjectBegin", name)
        self.current_object = None
        if self.stack and self.stack[-1][0] == "ObjectBegin":
            self.state = self.stack.pop()[1]

    def _on_object_instance(self, name, args, params, src, pos):
        if args[0] not in self.objects:
            raise src.error(pos, f"ObjectInstance: unknown object '{args[0]}'", args[0])
        for rec in self.objects[args[0]]:
            s2 = rec.state.copy()
            s2.ctm = self.state.ctm @ rec.state.ctm
            self.shape(rec.kind, rec.params, s2, rec.src, rec.pos)

    def _on_shape(self, name, args, params, src, pos):
        """A shape: added now, or recorded for ObjectInstance inside ObjectBegin / ObjectEnd."""
        if not self.in_world:
            raise src.error(pos, "Shape before WorldBegin", args[0])
        if self.current_object is not None:
            self.objects[self.current_object].append(_ShapeRec(args[0], params, self.state.copy(), src, pos))
            return
        self.shape(args[0], params, self.state.copy(), src, pos)

    DIRECTIVE_HANDLERS = {
        "Translate": _on_translate, "Scale": _on_scale, "Rotate": _on_rotate, "LookAt": _on_look_at,
        "Transform": _on_transform, "ConcatTransform": _on_concat_transform, "Identity": _on_identity,
        "CoordinateSystem": _on_coordinate_system, "CoordSysTransform": _on_coord_sys_transform,
        "ReverseOrientation": _on_reverse_orientation,
        "AttributeBegin": _on_block_begin, "TransformBegin": _on_block_begin,
        "AttributeEnd": _on_block_end, "TransformEnd": _on_block_end,
        "WorldBegin": _on_world_begin, "WorldEnd": _on_world_end,
        "Camera": _on_camera, "Film": _on_film, "Integrator": _on_integrator,
        **dict.fromkeys(_IGNORED_DIRECTIVES, _on_ignored),
        "MakeNamedMedium": _on_medium, "MediumInterface": _on_medium,
        "Include": _on_include, "Import": _on_include,
        "Texture": _on_texture, "Material": _on_material, "MakeNamedMaterial": _on_make_named_material,
        "NamedMaterial": _on_named_material, "AreaLightSource": _on_area_light_source,
        "LightSource": _on_light_source,
        "ObjectBegin": _on_object_begin, "ObjectEnd": _on_object_end, "ObjectInstance": _on_object_instance,
        "Shape": _on_shape,
    }

    # ------------------------------------------------------------------------------- colours
    def rgb(self, params: Params, name, default=None, src=None, pos=0):
        """An rgb / spectrum / blackbody / float parameter as an RGB triple (or default)."""
        p = params.get(name)
        if p is None:
            return default
        if p.type == "rgb":
            return tuple(float(x) for x in params.nums(p, exact=3))
        if p.type == "float":
            v = float(params.nums(p, exact=1)[0])
            return (v, v, v)
        if p.type == "blackbody":
            T = float(params.nums(p, exact=1)[0])
            if T <= 0:
                raise params._err(p, f"temperature must be > 0, got {T:g}")
            self.note(p.src, p.pos, f"{params.directive} parameter {p.decl}: blackbody approximated by Planck's "
                                    f"law at {', '.join(f'{w:g}' for w in RGB_WAVELENGTHS)} nm (R, G, B)")
            return _blackbody_rgb(T)
        if p.type == "spectrum":
            v = p.values
            if isinstance(v, list) and len(v) == 1 and isinstance(v[0], str):
                return self.named_spectrum(params, p, v[0])
            data = params.nums(p, multiple=2)
            if data.size < 2:
                raise params._err(p, "expected (wavelength value) pairs")
            self.note(p.src, p.pos, f"{params.directive} parameter {p.decl}: sampled spectrum evaluated at "
                                    f"{', '.join(f'{w:g}' for w in RGB_WAVELENGTHS)} nm for R, G, B")
            return _sampled_to_rgb(data[0::2], data[1::2])
        if p.type == "texture":
            self.note(p.src, p.pos, f"{params.directive} parameter {p.decl}: a texture is only supported "
                                    "for a diffuse reflectance; the default value is used")
            return default
        raise params._err(p, "expected type rgb, spectrum, blackbody or float")

    def named_spectrum(self, params: Params, p: Param, sname: str) -> tuple:
        """A spectrum parameter given by name: one of NAMED_SPECTRA, or a file of (wavelength value)
        pairs sampled at RGB_WAVELENGTHS."""
        if sname in NAMED_SPECTRA:
            return NAMED_SPECTRA[sname]
        f = self.resolve(sname, p.src, p.pos, "spectrum file", required=False)
        if f is None:
            raise params._err(p, f"unknown named spectrum or missing file '{sname}' (known names: "
                                 f"{', '.join(NAMED_SPECTRA)})")
        try:
            data = np.array(" ".join(line.split("#")[0] for line in
                                     f.read_text().splitlines()).split(), dtype=np.float64)
        except ValueError:
            raise params._err(p, f"spectrum file '{f}' is not a list of (wavelength value) pairs") from None
        if data.size < 2 or data.size % 2:
            raise params._err(p, f"spectrum file '{f}': expected (wavelength value) pairs")
        self.note(p.src, p.pos, f"spectrum file '{sname}': sampled at "
                                f"{', '.join(f'{w:g}' for w in RGB_WAVELENGTHS)} nm for R, G, B")
        return _sampled_to_rgb(data[0::2], data[1::2])

    def reflectance(self, params: Params, name, default):
        """(rgb, texture index or -1, uv mapping or None) of a reflectance parameter."""
        p = params.items.get(name)
        if p is not None and p.type == "texture":
            p.used = True
            tname = params.string(name)
            if tname not in self.tex_named:
                raise p.src.error(p.pos, f"{params.directive}: unknown texture '{tname}' (defined: "
                                         f"{', '.join(self.tex_named) or 'none'})", tname)
            t = self.tex_named[tname]
            if t[0] == "const":
                return t[1], -1, None
            return default, t[1], t[2]
        return self.rgb(params, name, default), -1, None

    # ------------------------------------------------------------------------------ textures
    def texture(self, args, params: Params, src: Source, pos: int):
        """Texture "name" "class" "type": a named constant colour or image for reflectance parameters."""
        tname, tclass, ttype = args
        if tclass not in ("spectrum", "float", "color"):
            raise src.error(pos, f'Texture "{tname}": the class must be "spectrum" or "float", got "{tclass}"',
                            tclass)
        if tclass == "float":
            self.note(src, pos, f'Texture "{tname}" "float": float textures are not supported (a parameter '
                                'that uses it gets its default)')
            self.tex_named[tname] = ("const", (0.5, 0.5, 0.5))
            params.items.clear()
            return
        if ttype == "constant":
            self.tex_named[tname] = ("const", self.rgb(params, "value", (1.0, 1.0, 1.0)))
            self.unused(params, f'Texture "{ttype}"')
            return
        if ttype == "scale":
            inner, tex, mp = self.reflectance(params, "tex", (1.0, 1.0, 1.0))
            sc = params.float("scale", 1.0)
            if tex >= 0:
                scaled = self.builder.add_texture((self.builder.textures[tex] * sc).astype(np.float32))
                self.tex_named[tname] = ("image", scaled, mp)
            else:
                self.tex_named[tname] = ("const", tuple(c * sc for c in inner))
            self.unused(params, f'Texture "{ttype}"')
            return
        if ttype != "imagemap":
            self.note(src, pos, f'Texture "{tname}" "{ttype}": texture type not supported, replaced by a '
                                'constant 0.5 grey')
            params.items.clear()
            self.tex_named[tname] = ("const", (0.5, 0.5, 0.5))
            return
        self.tex_named[tname] = self.image_texture(tname, params, src, pos)

    def image_texture(self, tname, params: Params, src: Source, pos: int):
        """Texture "imagemap" -> ("image", texture index, uv mapping or None); a missing file (noted)
        -> ("const", 0.5 grey). Each (file, encoding, scale, invert) is read once."""
        fname = params.string("filename")
        if fname is None:
            raise src.error(pos, f'Texture "{tname}": required parameter "string filename" is missing', tname)
        encoding = params.string("encoding", "sRGB")
        scale = params.float("scale", 1.0)
        invert = params.bool("invert", False)
        params.string("filter")         # we always filter bilinearly: noted below if not bilinear
        flt = params.items["filter"].values[0] if "filter" in params else "bilinear"
        if flt not in ("bilinear", "point"):
            self.note(src, pos, f'Texture "imagemap" parameter "string filter" "{flt}": looked up bilinearly '
                                '(no mip-mapping)')
        wrap = params.string("wrap", "repeat")
        if wrap != "repeat":
            self.note(src, pos, f'Texture "imagemap" parameter "string wrap" "{wrap}": not supported, repeated')
        params.float("maxanisotropy")
        mapping = params.string("mapping", "uv")
        if mapping != "uv":
            self.note(src, pos, f'Texture "{tname}": mapping "{mapping}" not supported, "uv" used')
        uvmap = (params.float("uscale", 1.0), params.float("vscale", 1.0),
                 params.float("udelta", 0.0), params.float("vdelta", 0.0))
        self.unused(params, 'Texture "imagemap"')
        f = self.resolve(fname, src, pos, "texture file", required=False)
        if f is None:
            self.note(src, pos, f'Texture "{tname}": image file "{fname}" not found; replaced by a constant '
                                '0.5 grey')
            return ("const", (0.5, 0.5, 0.5))
        key = (os.path.abspath(f), encoding, scale, invert)
        if key not in self.tex_cache:
            img = _read_texture(f, encoding, src, pos)
            if invert:
                img = np.clip(1.0 - img, 0.0, None)
            if scale != 1.0:
                img = img * scale
            self.tex_cache[key] = self.builder.add_texture(np.ascontiguousarray(img, dtype=np.float32))
        return ("image", self.tex_cache[key], None if uvmap == (1.0, 1.0, 0.0, 0.0) else uvmap)

    # ----------------------------------------------------------------------------- materials
    def add_material(self, m: Optional[MaterialDesc], uvmap=None) -> Optional[int]:
        if m is None:
            return -1
        i = self.builder.add_material(m)
        if uvmap is not None:
            self.mat_uvmap[i] = uvmap
        return i

    def material(self, mtype, params: Params, src: Source, pos: int, name: str) -> int:
        """A Material / MakeNamedMaterial of type ``mtype`` -> a material index (-1: shapes using it are
        skipped): its handler in MATERIAL_HANDLERS; an unknown type becomes a 0.5 grey diffuse."""
        handler = self.MATERIAL_HANDLERS.get(mtype, _Importer._unsupported_material)
        return handler(self, mtype, params, src, pos, name)

    def _diffuse_material(self, mtype, params, src, pos, name):
        key = "reflectance" if mtype == "diffuse" else "Kd"
        rgb, tex, mp = self.reflectance(params, key, (0.5, 0.5, 0.5))
        if mtype == "matte":
            params.get("sigma")
        self.unused(params, f'Material "{mtype}"')
        return self.add_material(MaterialDesc(name, MAT_DIFFUSE, albedo=_clamp01(rgb), texture=tex), mp)

    def _layered_as_diffuse(self, mtype, params, src, pos, name):
        """coateddiffuse, plastic, ...: the diffuse base layer only."""
        key = "reflectance" if mtype in ("coateddiffuse", "diffusetransmission") else "Kd"
        rgb, tex, mp = self.reflectance(params, key, (0.5, 0.5, 0.5))
        self.note(src, pos, f'Material "{mtype}": approximated as "diffuse" with its {key} (the coating / '
                            'specular layer / transmission is dropped)')
        params.items.clear()
        return self.add_material(MaterialDesc(name, MAT_DIFFUSE, albedo=_clamp01(rgb), texture=tex), mp)

    def _conductor_material(self, mtype, params, src, pos, name):
        """conductor, metal (pbrt-v3) and coatedconductor (its conductor.* parameters): GGX with the
        (eta, k) or the reflectance given; effectively smooth (alpha < 1e-3) -> a tinted mirror."""
        what = f'Material "{mtype}"'
        pre = "conductor." if mtype == "coatedconductor" else ""
        if mtype == "coatedconductor":
            self.note(src, pos, 'Material "coatedconductor": approximated as "conductor" with its '
                                'conductor.* parameters (the dielectric coating is dropped)')
        refl = self.rgb(params, pre + "reflectance")
        if refl is not None:
            eta, k = ior_from_reflectance(refl)
            params.get(pre + "eta"), params.get(pre + "k")
        else:
            eta = self.rgb(params, pre + "eta", NAMED_SPECTRA["metal-Cu-eta"])
            k = self.rgb(params, pre + "k", NAMED_SPECTRA["metal-Cu-k"])
        rough = params.float(pre + "roughness", 0.0 if mtype != "metal" else 0.01)
        ur = params.float(pre + "uroughness", rough)
        vr = params.float(pre + "vroughness", rough)
        remap = params.bool("remaproughness", True)
        if ur != vr:
            self.note(src, pos, f'{what}: anisotropic roughness (uroughness {ur:g} != vroughness {vr:g}) '
                                'replaced by their mean (isotropic GGX)')
        r = 0.5 * (ur + vr)
        if r < 0:
            raise src.error(pos, f"{what}: roughness must be >= 0, got {r:g}", "roughness")
        alpha = math.sqrt(r) if remap else r
        if mtype == "coatedconductor":
            params.items.clear()
        self.unused(params, what)
        if alpha < 1e-3:
            self.note(src, pos, f'{what} with roughness {r:g}: a smooth conductor, imported as a "mirror" '
                                'tinted with its Fresnel reflectance at normal incidence')
            return self.add_material(MaterialDesc(name, MAT_MIRROR, albedo=normal_incidence_reflectance(eta, k)))
        if alpha > 1.0:
            self.note(src, pos, f"{what}: GGX alpha {alpha:g} clamped to 1")
            alpha = 1.0
        return self.add_material(MaterialDesc(name, MAT_CONDUCTOR, albedo=(1.0, 1.0, 1.0), alpha=alpha,
                                              eta=tuple(float(x) for x in eta), k=tuple(float(x) for x in k)))

    def _dielectric_material(self, mtype, params, src, pos, name):
        """dielectric, glass (pbrt-v3), thindielectric: a smooth dielectric with the mean eta."""
        what = f'Material "{mtype}"'
        key = "eta" if mtype != "glass" or "eta" in params else "index"
        p = params.items.get(key)
        if p is not None and p.type == "spectrum":
            rgb = self.rgb(params, key)
            eta = float(np.mean(rgb))
            if max(rgb) - min(rgb) > 1e-6:
                self.note(src, pos, f"{what}: a dispersive eta is replaced by its mean {eta:g}")
        else:
            eta = params.float(key, 1.5)
        rough = params.float("roughness", 0.0)
        ur, vr = params.float("uroughness", rough), params.float("vroughness", rough)
        params.get("remaproughness")
        if mtype == "glass":
            params.get("Kr"), params.get("Kt")
        if max(ur, vr) > 0:
            self.note(src, pos, f"{what}: rough dielectrics are not supported; imported as smooth glass")
        if mtype == "thindielectric":
            self.note(src, pos, 'Material "thindielectric": imported as a (thick) smooth "dielectric"')
        self.unused(params, what)
        if not eta > 0:
            raise src.error(pos, f"{what}: eta must be > 0, got {eta:g}", "eta")
        if eta == 1.0:
            self.note(src, pos, f"{what} with eta 1: an invisible interface; shapes using it are skipped")
            return self.add_material(None)
        return self.add_material(MaterialDesc(name, MAT_DIELECTRIC, albedo=(1.0, 1.0, 1.0), ior=eta))

    def _mirror_material(self, mtype, params, src, pos, name):
        rgb = self.rgb(params, "Kr", (0.9, 0.9, 0.9))
        self.unused(params, f'Material "{mtype}"')
        return self.add_material(MaterialDesc(name, MAT_MIRROR, albedo=_clamp01(rgb)))

    def _interface_material(self, mtype, params, src, pos, name):
        self.note(src, pos, f'Material "{mtype}": a medium boundary; shapes using it are skipped (no media)')
        params.items.clear()
        return self.add_material(None)

    def _mix_material(self, mtype, params, src, pos, name):
        """mix: its first material when that is a named material already defined."""
        names = params.get("materials")
        params.items.clear()
        if names is not None and isinstance(names.values, list) and names.values and \
                names.values[0] in self.named_materials:
            self.note(src, pos, 'Material "mix": replaced by its first material')
            return self.named_materials[names.values[0]]
        self.note(src, pos, 'Material "mix": not supported, replaced by a 0.5 grey diffuse')
        return self.add_material(MaterialDesc(name, MAT_DIFFUSE, albedo=(0.5, 0.5, 0.5)))

    def _unsupported_material(self, mtype, params, src, pos, name):
        self.note(src, pos, f'Material "{mtype}": not supported, replaced by a 0.5 grey diffuse')
        params.items.clear()
        return self.add_material(MaterialDesc(name, MAT_DIFFUSE, albedo=(0.5, 0.5, 0.5)))

    MATERIAL_HANDLERS = {
        "diffuse": _diffuse_material, "matte": _diffuse_material,
        **dict.fromkeys(("coateddiffuse", "plastic", "substrate", "uber", "translucent", "diffusetransmission"),
                        _layered_as_diffuse),
        **dict.fromkeys(("conductor", "metal", "coatedconductor"), _conductor_material),
        **dict.fromkeys(("dielectric", "glass", "thindielectric"), _dielectric_material),
        "mirror": _mirror_material,
        **dict.fromkeys(("interface", "", "none"), _interface_material),
        "mix": _mix_material,
    }

    def area_light(self, ltype, params: Params, src, pos):
        if ltype != "diffuse":
            self.note(src, pos, f'AreaLightSource "{ltype}": not supported; the shapes are not emitters')
            self.state.area = None
            params.items.clear()
            return
        L = self.rgb(params, "L", (1.0, 1.0, 1.0))
        scale = params.float("scale", 1.0)
        two = params.bool("twosided", False)
        if params.get("power") is not None:
            self.note(src, pos, 'AreaLightSource "diffuse" parameter "float power": not supported, ignored '
                                '(L and scale are used)')
        if params.get("filename") is not None:
            self.note(src, pos, 'AreaLightSource "diffuse" parameter "string filename": image emitters are '
                                'not supported, L is used')
        self.unused(params, 'AreaLightSource "diffuse"')
        rad = tuple(max(0.0, c * scale) for c in L)
        self.state.area = (rad, two) if max(rad) > 0 else None

    # -------------------------------------------------------------------------------- shapes
    def current_material(self, st: GState) -> int:
        if st.material is not None:
            return st.material
        if self.default_material is None:
            self.default_material = self.add_material(MaterialDesc("default", MAT_DIFFUSE, albedo=(0.5, 0.5, 0.5)))
        return self.default_material

    def shape(self, kind, params: Params, st: GState, src: Source, pos: int):
        """A Shape (or an instance of one) with the graphics state ``st``: its triangles, in world space,
        through add_tris, or an analytic sphere. Shapes with a skipped material (-1) are skipped."""
        self.n_shapes += 1
        mi = self.current_material(st)
        label = f"{kind}_{self.n_shapes - 1}"
        if mi < 0:
            params.items.clear()
            return
        if kind == "sphere":
            self.sphere(params, st, src, pos, mi, label)
            return
        source = None
        if kind in ("trianglemesh", "loopsubdiv", "bilinearmesh"):
            p, n, uvs = self.mesh_triangles(kind, params, src, pos)
        elif kind == "plymesh":
            p, n, uvs, source, label = self.ply_triangles(params, src, pos)
        else:
            self.note(src, pos, f'Shape "{kind}": shape type not supported, skipped')
            params.items.clear()
            return
        self.unused(params, f'Shape "{kind}"')
        self.add_tris(p, n, uvs, st, mi, label, kind, source, src, pos)

    def mesh_triangles(self, kind, params: Params, src: Source, pos: int):
        """trianglemesh / loopsubdiv (its control mesh) / bilinearmesh (each quad split in two) ->
        per-corner (positions, normals or None, uvs or None) in object space."""
        what = f'Shape "{kind}"'
        P = params.points("P", ("point3",), 3)
        if P is None:
            raise src.error(pos, f'{what}: required parameter "point3 P" is missing', kind)
        P = P[0]
        per = 4 if kind == "bilinearmesh" else 3
        ind = params.ints("indices", multiple=per)
        if ind is None:
            if len(P) != per:
                raise src.error(pos, f'{what}: "integer indices" is required unless there are exactly '
                                     f'{per} vertices (got {len(P)})', kind)
            idx, ip = np.arange(per), None
        else:
            idx, ip = ind
        if kind == "loopsubdiv":
            self.note(src, pos, 'Shape "loopsubdiv": the control mesh is rendered without subdivision')
            params.get("levels")
        if idx.size and (idx.min() < 0 or idx.max() >= len(P)):
            raise (ip.src.error(ip.pos, f"{what}: index {int(idx.max() if idx.max() >= len(P) else idx.min())}"
                                f" out of range (there are {len(P)} vertices)", ip.decl))
        N = params.points("N", ("normal3",), 3)
        uvp = params.points("uv", ("point2", "float"), 2) if "uv" in params else params.points("st", ("point2", "float"), 2)
        for arr in (N, uvp):
            if arr is not None and len(arr[0]) != len(P):
                raise arr[1].src.error(arr[1].pos, f"{what}: {arr[1].decl} has {len(arr[0])} entries, "
                                                   f"expected one per vertex ({len(P)})", arr[1].decl)
        N = None if N is None else N[0]
        uv = None if uvp is None else uvp[0]
        params.get("S")
        if "S" in params.items:
            self.note(src, pos, f'{what} parameter "vector3 S": tangents are not used')
        if "faceIndices" in params.items:
            params.get("faceIndices")
        if kind == "bilinearmesh":
            tri, uvs = _bilinear_triangles(idx.reshape(-1, 4), uv)
        else:
            tri = idx.reshape(-1, 3)
            uvs = None if uv is None else uv[tri]
        return P[tri], None if N is None else N[tri], uvs

    def ply_triangles(self, params: Params, src: Source, pos: int):
        """plymesh -> (positions, normals, uvs, source file, label = the file's stem); each file is read
        once (instanced shapes share it)."""
        what = 'Shape "plymesh"'
        fname = params.string("filename")
        if fname is None:
            raise src.error(pos, f'{what}: required parameter "string filename" is missing', "plymesh")
        f = self.resolve(fname, src, pos, "mesh file")
        key = os.path.abspath(f)
        if key not in self.mesh_cache:
            self.mesh_cache[key] = load_mesh(Ctx(f"{src.label}: line {src.line(pos)}"), f, None, f"'{fname}'")
        tris = self.mesh_cache[key]
        n = tris.normals
        if n is not None and not np.isfinite(n).all():
            n = np.where(np.isfinite(n), n, 0.0)
        if params.get("displacement") is not None:
            self.note(src, pos, f'{what} parameter "texture displacement": not supported, ignored')
        params.get("edgelength")
        return tris.positions, n, tris.uvs, tris.source, Path(fname).stem

    def sphere(self, params, st: GState, src, pos, mi, label):
        r = params.float("radius", 1.0)
        zmin, zmax = params.float("zmin", -r), params.float("zmax", r)
        phimax = params.float("phimax", 360.0)
        if zmin > -r or zmax < r or phimax < 360.0:
            self.note(src, pos, 'Shape "sphere": partial spheres (zmin / zmax / phimax) are not supported; '
                                'rendered whole')
        self.unused(params, 'Shape "sphere"')
        if not r > 0:
            raise src.error(pos, f'Shape "sphere": radius must be > 0, got {r:g}', "radius")
        sc = similarity_scale(st.ctm)
        if st.area is not None or sc is None:
            import trimesh
            ico = trimesh.creation.icosphere(subdivisions=3, radius=r)
            v, f = np.asarray(ico.vertices, float), np.asarray(ico.faces, np.int64)
            why = ("an emitting sphere (area lights are triangles)" if st.area is not None
                   else "a sphere under a non-uniform scale")
            self.note(src, pos, f'Shape "sphere": {why} is tessellated ({len(f)} triangles)')
            self.add_tris(v[f], v[f] / r, None, st, mi, label, "sphere", None, src, pos)
            return
        if st.ro:
            self.note(src, pos, 'Shape "sphere": ReverseOrientation on an analytic sphere is not supported '
                                '(its normal stays outward)')
        c = apply_points(st.ctm, np.zeros(3))
        self.builder.add_sphere(c, r * sc, mi, name=label)

    def add_tris(self, p, n, uv, st: GState, mi, label, kind, source, src, pos):
        m = st.ctm
        det = np.linalg.det(m[:3, :3])
        if not np.isfinite(det) or abs(det) < 1e-300:
            raise src.error(pos, f"Shape \"{kind}\": the transform is singular", kind)
        pw = apply_points(m, p)
        if n is not None:
            n = apply_normals(m, n)
            if st.ro:
                n = -n
            e = np.cross(pw[:, 1] - pw[:, 0], pw[:, 2] - pw[:, 0])
            s = np.einsum("ij,ij->i", e, n.sum(axis=1))
            has = np.abs(n).sum(axis=(1, 2)) > 0
            swap = np.where(has, s < 0, (det < 0) ^ st.ro)
        else:
            swap = np.full(len(pw), bool((det < 0) ^ st.ro))
        if swap.any():
            order = np.where(swap[:, None], np.array([0, 2, 1]), np.array([0, 1, 2]))
            rows = np.arange(len(pw))[:, None]
            pw = pw[rows, order]
            n = None if n is None else n[rows, order]
            uv = None if uv is None else uv[rows, order]
        if uv is not None and mi in self.mat_uvmap:
            su, sv, du, dv = self.mat_uvmap[mi]
            uv = uv * np.array([su, sv]) + np.array([du, dv])
        p32 = pw.astype(np.float32)
        if not np.isfinite(p32).all():
            raise src.error(pos, f'Shape "{kind}": vertices overflow float32 after the transform', kind)
        emission, two_sided = st.area if st.area is not None else ((0.0, 0.0, 0.0), False)
        dropped = self.builder.add_triangles(p32, n, uv, mi, name=label, kind=kind, emission=emission,
                                             two_sided=two_sided, source=source)
        if dropped:
            if self.dropped[0] == 0:
                self.dropped[2] = f"{Path(src.label).name}:{src.line(pos)}"
            self.dropped[0] += dropped
            self.dropped[1] += 1

    # --------------------------------------------------------------------------------- build
    def build(self) -> Scene:
        """The Scene of everything parsed; the warning of what was approximated is given here."""
        if self.stack:
            kind = self.stack[-1][0]
            raise SceneError(f"{kind} without a matching {kind.replace('Begin', 'End')} at the end of the "
                             "file", file=self.label)
        camera = self.camera_desc()
        if not self.builder.has_light:
            raise SceneError("scene has no area light (AreaLightSource \"diffuse\" on a shape): nothing "
                             "would be lit", file=self.label)
        if not self.builder.materials:
            self.current_material(GState())
        if self.dropped[0]:
            d, k, loc = self.dropped
            self.notes[f"{d} degenerate (zero-area) triangle{'s' if d != 1 else ''} dropped, in {k} "
                       f"shape{'s' if k != 1 else ''}"] = [loc, 1]
        return self.builder.build(camera, max_segments=self.maxdepth + 1, source=str(self.main),
                                  warnings=self.import_warnings())

    def camera_desc(self) -> CameraDesc:
        """The Camera directive's perspective camera (pbrt's default without one) at the Film's size;
        pbrt's fov is on the shorter image axis, ours vertical."""
        w, h = self.film
        if self.camera is None:
            ctm, fov, src, cpos = np.eye(4), 90.0, None, 0
        else:
            ctm, fov, src, cpos = self.camera
        if not 0 < fov < 180:
            raise SceneError(f"Camera: fov must be in (0, 180), got {fov:g}", file=self.label, field="fov")
        c2w = np.linalg.inv(ctm)
        a = c2w[:3, :3]
        origin = c2w[:3, 3].copy()
        right, up, fwd = a[:, 0], a[:, 1], a[:, 2]
        g = a.T @ a
        if not np.allclose(g / g[2, 2], np.eye(3), atol=1e-4):
            self.note(src, cpos, "Camera: the camera transform scales or shears; only its position and "
                                 "axis directions are used")
        handed = "left" if np.dot(right, np.cross(up, fwd)) > 0 else "right"
        vfov = fov if w >= h else math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * h / w))
        fwd_n = fwd / np.linalg.norm(fwd)
        return CameraDesc(origin=origin, target=origin + fwd_n, up=up / np.linalg.norm(up), fov=vfov,
                          width=int(w), height=int(h), handedness=handed)

    def import_warnings(self) -> list:
        """The one UserWarning listing every note (with its first location), as the Scene's ``warnings``."""
        lines = [f"  - {loc + ': ' if loc else ''}{msg}{f' ({c} times)' if c > 1 else ''}"
                 for msg, (loc, c) in self.notes.items()]
        return import_warnings(self.label, "pbrt", lines, stacklevel=5)


if set(_Importer.DIRECTIVE_HANDLERS) != set(_DIRECTIVES):      # every parsed directive has a handler
    raise AssertionError("pbrt: DIRECTIVE_HANDLERS and _DIRECTIVES name different directives")


def _tokstr(t: Optional[Token]):
    if t is None:
        return ""
    return t.value if t.kind != "array" else _show(t.value)


def _clamp01(rgb):
    return tuple(float(min(max(c, 0.0), 1.0)) for c in rgb)


def _look_at(src, pos, eye, look, up) -> np.ndarray:
    """pbrt's LookAt: the camera-from-world matrix (left-handed camera: x = up x dir)."""
    d = look - eye
    if np.linalg.norm(d) == 0:
        raise src.error(pos, "LookAt: the eye and the look-at point are the same", "LookAt")
    d = d / np.linalg.norm(d)
    if np.linalg.norm(up) == 0 or np.linalg.norm(np.cross(up / np.linalg.norm(up), d)) < 1e-9:
        raise src.error(pos, "LookAt: the up vector is zero or parallel to the view direction", "LookAt")
    right = np.cross(up / np.linalg.norm(up), d)
    right /= np.linalg.norm(right)
    new_up = np.cross(d, right)
    w2c_inv = np.eye(4)           # world-from-camera
    w2c_inv[:3, 0], w2c_inv[:3, 1], w2c_inv[:3, 2], w2c_inv[:3, 3] = right, new_up, d, eye
    return np.linalg.inv(w2c_inv)


def _bilinear_triangles(quads: np.ndarray, uv):
    """Bilinear patches (vertex indices, pbrt's order p00 p10 p01 p11) -> two triangles each, and their
    per-corner uvs (the patch's (u, v) when the mesh has none)."""
    tri = np.concatenate([quads[:, [0, 1, 3]], quads[:, [0, 3, 2]]], axis=1).reshape(-1, 3)
    if uv is not None:
        return tri, uv[tri]
    quv = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    uvs = np.concatenate([np.broadcast_to(quv[[0, 1, 3]], (len(quads), 3, 2)),
                          np.broadcast_to(quv[[0, 3, 2]], (len(quads), 3, 2))], axis=1).reshape(-1, 3, 2)
    return tri, uvs


def _read_texture(path: Path, encoding: str, src: Source, pos: int) -> np.ndarray:
    """An image file as HxWx3 float32 linear, row 0 = top (pbrt and our v = 1); integer pixels are
    decoded by ``encoding`` (sRGB, linear or "gamma <g>")."""
    try:
        img, is_float = read_rgb(path)
    except ImageReadError as e:
        raise src.error(pos, f"cannot read texture image '{path}': {e}", str(path)) from None
    if not is_float:
        enc = encoding.strip()
        if enc.lower() == "srgb":
            img = srgb_to_linear(img)
        elif enc.lower().startswith("gamma"):
            try:
                g = float(enc.split()[1])
            except (IndexError, ValueError):
                raise src.error(pos, f"texture encoding '{encoding}': expected \"gamma <value>\"", encoding) from None
            img = np.power(np.clip(img, 0, None), g)
        elif enc.lower() != "linear":
            raise src.error(pos, f"texture encoding '{encoding}' is not one of sRGB, linear, gamma <g>", encoding)
    return np.ascontiguousarray(img, np.float32)


def load_pbrt(path, assets=None) -> Scene:
    """Import a pbrt-v4 scene file. ``assets``: extra folders searched for relative file names after
    the including file's folder and the main file's folder (see docs/formats.md)."""
    path = Path(path)
    imp = _Importer(path, assets)
    imp.parse_file(path, str(path))
    return imp.build()
