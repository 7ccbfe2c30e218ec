"""Small validators shared by the scene loader: every failure is a SceneError naming file and field."""
from __future__ import annotations

import difflib
import math
import numbers

import numpy as np

from ..errors import SceneError


class Ctx:
    """Where we are: the scene file label used in every message ("<dict>" for a dict)."""

    def __init__(self, file: str, suffix: str = ""):
        self.file = file
        self.suffix = suffix

    def error(self, message: str, field=None) -> SceneError:
        return SceneError(message + self.suffix, file=self.file, field=field)

    def for_shape(self, name: str) -> "Ctx":
        """The same file, messages ending with " (shape 'name')"."""
        return Ctx(self.file, f" (shape '{name}')")


def _join(items) -> str:
    return ", ".join(str(i) for i in items)


def check_keys(ctx: Ctx, d, field: str, allowed, required=()) -> dict:
    """`d` must be a dict whose keys are all in `allowed` and include all of `required`."""
    if not isinstance(d, dict):
        raise ctx.error(f"expected an object ({{...}}), got {type(d).__name__}", field)
    for key in d:
        if not isinstance(key, str):
            raise ctx.error(f"keys must be strings, got {key!r}", field)
        if key not in allowed:
            sub = f"{field}.{key}" if field else key
            close = difflib.get_close_matches(key, list(allowed), n=1, cutoff=0.6)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ctx.error(f"unknown field '{key}' (allowed: {_join(allowed)}){hint}", sub)
    for key in required:
        if key not in d:
            sub = f"{field}.{key}" if field else key
            raise ctx.error("required field is missing", sub)
    return d


FLOAT32_MAX = float(np.finfo(np.float32).max)


def is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def number(ctx: Ctx, x, field: str, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    """A finite real number within [lo, hi] (or open bounds)."""
    if not is_number(x):
        raise ctx.error(f"expected a number, got {x!r}", field)
    v = float(x)
    if not math.isfinite(v):
        raise ctx.error(f"value must be finite, got {v}", field)
    if abs(v) > FLOAT32_MAX:
        raise ctx.error(f"value {v:g} is outside the float32 range of the kernels (|x| <= 3.4e38)", field)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ctx.error(f"value {v:g} must be {'>' if lo_open else '>='} {lo:g}", field)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ctx.error(f"value {v:g} must be {'<' if hi_open else '<='} {hi:g}", field)
    return v


def integer(ctx: Ctx, x, field: str, lo=None) -> int:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Integral):
        if is_number(x) and float(x).is_integer():
            x = int(x)
        else:
            raise ctx.error(f"expected an integer, got {x!r}", field)
    v = int(x)
    if lo is not None and v < lo:
        raise ctx.error(f"value {v} must be >= {lo}", field)
    return v


def boolean(ctx: Ctx, x, field: str) -> bool:
    if not isinstance(x, bool):
        raise ctx.error(f"expected true or false, got {x!r}", field)
    return x


def string(ctx: Ctx, x, field: str) -> str:
    if not isinstance(x, str) or not x:
        raise ctx.error(f"expected a non-empty string, got {x!r}", field)
    return x


def vector(ctx: Ctx, x, field: str, n: int = 3) -> np.ndarray:
    """A list of exactly n finite numbers."""
    if not isinstance(x, (list, tuple)):
        raise ctx.error(f"expected a list of {n} numbers, got {x!r}", field)
    if len(x) != n:
        raise ctx.error(f"expected {n} numbers, got {len(x)}: {list(x)!r}", field)
    return np.array([number(ctx, c, f"{field}[{i}]") for i, c in enumerate(x)], dtype=np.float64)


def color(ctx: Ctx, x, field: str, lo=0.0, hi=None) -> tuple:
    """An RGB triple: a list of 3 numbers, or one number for grey. Each component within [lo, hi]."""
    if is_number(x):
        v = number(ctx, x, field, lo=lo, hi=hi)
        return (v, v, v)
    if not isinstance(x, (list, tuple)):
        raise ctx.error(f"expected a number or a list of 3 numbers [r, g, b], got {x!r}", field)
    if len(x) != 3:
        raise ctx.error(f"expected 3 numbers [r, g, b], got {len(x)}: {list(x)!r}", field)
    return tuple(number(ctx, c, f"{field}[{i}]", lo=lo, hi=hi) for i, c in enumerate(x))


def array(ctx: Ctx, x, field: str, cols: int, kind: str = "float", min_rows: int = 1) -> np.ndarray:
    """An (N, cols) array from nested lists, checked vectorised (inline meshes can be big).

    kind "float": real numbers, all finite; kind "int": integers.
    """
    if isinstance(x, np.ndarray):
        a = x
    else:
        if not isinstance(x, (list, tuple)):
            raise ctx.error(f"expected a list of [{', '.join(['...'] * cols)}] rows, got {x!r}", field)
        try:
            a = np.asarray(x)
        except (ValueError, TypeError):
            a = None
        if a is None or a.dtype == object:
            # ragged rows: find the first bad one for the message
            for i, row in enumerate(x):
                if not isinstance(row, (list, tuple)) or len(row) != cols:
                    raise ctx.error(f"row {i}: expected {cols} numbers, got {row!r}", f"{field}[{i}]")
            raise ctx.error("expected numbers", field)
    if a.ndim != 2 or a.shape[1] != cols:
        if a.ndim == 2:
            raise ctx.error(f"expected rows of {cols} numbers, got rows of {a.shape[1]}", field)
        raise ctx.error(f"expected a list of rows of {cols} numbers, got an array of shape {a.shape}", field)
    if a.shape[0] < min_rows:
        raise ctx.error(f"expected at least {min_rows} rows, got {a.shape[0]}", field)
    if a.dtype.kind == "b" or a.dtype.kind not in ("i", "u", "f"):
        raise ctx.error(f"expected numbers, got values of type {a.dtype}", field)
    if kind == "int":
        if a.dtype.kind == "f":
            if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                raise ctx.error("expected integer indices", field)
        return a.astype(np.int64)
    a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ctx.error(f"{int(bad.sum())} row(s) are not finite (NaN or inf), first: row {first} = "
                        f"{a[first].tolist()}", f"{field}[{first}]")
    return a
