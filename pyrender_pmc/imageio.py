"""Image files through OpenImageIO: EXR (float32, linear) and PNG (8-bit sRGB with exposure)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import PyrenderPMCError


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


def write_image(path, image: np.ndarray, exposure: float = 0.0) -> Path:
    """Write an HxWx3 linear image. ``.exr``: float32 linear; ``.png``: sRGB, scaled by 2**exposure."""
    from .options import validate_exposure
    exposure = validate_exposure(exposure)
    import OpenImageIO as oiio
    path = Path(path)
    img = np.ascontiguousarray(image, np.float32)
    if img.ndim != 3 or img.shape[2] not in (1, 3, 4):
        raise PyrenderPMCError(f"{path}: expected an HxWx3 image, got shape {img.shape}")
    ext = path.suffix.lower()
    if ext == ".exr":
        data, fmt = img, oiio.FLOAT
    elif ext in (".png", ".jpg", ".jpeg"):
        data = np.round(linear_to_srgb(img * (2.0 ** exposure)) * 255).astype(np.uint8)
        fmt = oiio.UINT8
    else:
        raise PyrenderPMCError(f"{path}: unsupported image extension {ext!r} (use .exr or .png)")
    spec = oiio.ImageSpec(img.shape[1], img.shape[0], img.shape[2], fmt)
    out = oiio.ImageOutput.create(str(path))
    if out is None or not out.open(str(path), spec):
        reason = ((out.geterror() if out is not None else "") or oiio.geterror() or "").strip()
        if not reason:
            import os
            parent = path.parent if str(path.parent) else Path(".")
            reason = ("the folder does not exist" if not parent.is_dir() else
                      "permission denied" if not os.access(parent, os.W_OK) else "unknown OpenImageIO error")
        raise PyrenderPMCError(f"{path}: cannot write image ({reason})")
    ok = out.write_image(data)
    out.close()
    if not ok:
        raise PyrenderPMCError(f"{path}: writing failed ({oiio.geterror()})")
    return path


def read_image(path) -> np.ndarray:
    """Read an image as HxWxC float32; PNG/JPEG are converted from sRGB to linear."""
    import OpenImageIO as oiio
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise PyrenderPMCError(f"{path}: cannot read image ({oiio.geterror()})")
    spec = inp.spec()
    data = inp.read_image(oiio.FLOAT)
    inp.close()
    data = np.asarray(data, np.float32).reshape(spec.height, spec.width, spec.nchannels)
    if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
        data = srgb_to_linear(data).astype(np.float32)
    return data
