"""Texture images for the importers: an image file read through OpenImageIO as RGB.

Each importer decides what the pixels mean (pbrt: the texture's "encoding"; glTF: sRGB colour) and
what an unreadable file becomes (pbrt: an error at the Texture line; glTF: a note).
"""
from __future__ import annotations

import numpy as np


class ImageReadError(Exception):
    """The file cannot be read; the message is OpenImageIO's."""


def read_rgb(path) -> tuple:
    """(image, stored_as_float) of an image file. image: HxWx3 float32, row 0 = top, the first three
    channels (a grey image repeated); stored_as_float: the file holds float / half / double pixels
    (linear), else integer pixels whose encoding (usually sRGB) the caller decodes."""
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ImageReadError(oiio.geterror())
    spec = inp.spec()
    data = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
    fmt = str(spec.format)
    inp.close()
    if data is None:
        raise ImageReadError(oiio.geterror())
    img = np.asarray(data, np.float32).reshape(spec.height, spec.width, spec.nchannels)
    img = img[:, :, :3] if spec.nchannels >= 3 else np.repeat(img[:, :, :1], 3, axis=2)
    return img, fmt in ("float", "half", "double")
