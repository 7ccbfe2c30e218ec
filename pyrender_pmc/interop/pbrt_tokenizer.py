"""pbrt-v4 scene-file tokenizer: comments, quoted strings, brackets, multi-line arrays.

Large meshes are mostly long bracketed runs of numbers; such a run is converted with one
``np.array(slice.split(), float)`` (no per-number Python work). Everything else goes through one
regular expression.

Tokens are ``Token(kind, value, pos)``:

* ``"word"``   a bare word: a directive name, or a bare number / bool (value: the text)
* ``"string"`` a quoted string (value: the unquoted text, escapes resolved)
* ``"array"``  a ``[ ... ]`` list (value: a float64 ndarray when every element is a number, else a
  Python list of str (quoted strings) / float / bool)

Every error is a SceneError naming the file, the line and the offending token.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError

_TOK = re.compile(r'\s+|#[^\n]*|"(?:[^"\\\n]|\\.)*"|\[|\]|[^\s\[\]"#]+|"')
_ESCAPES = {"b": "\b", "f": "\f", "n": "\n", "r": "\r", "t": "\t", "\\": "\\", "'": "'", '"': '"'}
_ESC = re.compile(r"\\(.)")


@dataclass
class Token:
    kind: str
    value: object
    pos: int


class Source:
    """A file's text with position -> line lookups for messages."""

    def __init__(self, text: str, label: str):
        self.text = text
        self.label = label

    def line(self, pos: int) -> int:
        return self.text.count("\n", 0, pos) + 1

    def error(self, pos: int, message: str, token=None) -> SceneError:
        tok = ""
        if token is not None:
            t = str(token)
            if len(t) > 40:
                t = t[:37] + "..."
            tok = f" (at '{t}')"
        return SceneError(f"line {self.line(pos)}: {message}{tok}", file=self.label)


def _unquote(s: str) -> str:
    body = s[1:-1]
    if "\\" in body:
        body = _ESC.sub(lambda m: _ESCAPES.get(m.group(1), m.group(1)), body)
    return body


def _scalar(src: Source, text: str, pos: int):
    if text == "true":
        return True
    if text == "false":
        return False
    try:
        return float(text)
    except ValueError:
        raise src.error(pos, "expected a number, a quoted string or true/false inside '[ ]'", text) from None


def _array_slow(src: Source, start: int):
    """Parse the array whose '[' is at text[start]; return (values, end position after ']')."""
    text, pos, out = src.text, start + 1, []
    n = len(text)
    while pos < n:
        m = _TOK.match(text, pos)
        s = m.group(0)
        c = s[0]
        if c.isspace() or c == "#":
            pass
        elif c == '"':
            if len(s) == 1 or s[-1] != '"':
                end = text.find("\n", pos)
                raise src.error(pos, "unterminated string (a string must close on its line)",
                                text[pos:end if end >= 0 else n])
            out.append(_unquote(s))
        elif c == "]":
            return out, m.end()
        elif c == "[":
            raise src.error(pos, "nested '[' inside an array", "[")
        else:
            out.append(_scalar(src, s, pos))
        pos = m.end()
    raise src.error(start, "unterminated '[': no matching ']' before the end of the file", "[")


def tokenize(text: str, label: str):
    """Return (Source, [Token])."""
    src = Source(text, label)
    toks = []
    pos, n = 0, len(text)
    match = _TOK.match
    while pos < n:
        m = match(text, pos)
        s = m.group(0)
        c = s[0]
        if c.isspace() or c == "#":
            pos = m.end()
            continue
        if c == '"':
            if len(s) == 1 or s[-1] != '"':
                end = text.find("\n", pos)
                raise src.error(pos, "unterminated string (a string must close on its line)",
                                text[pos:end if end >= 0 else n])
            toks.append(Token("string", _unquote(s), pos))
            pos = m.end()
            continue
        if c == "[":
            close = text.find("]", pos + 1)
            if close >= 0:
                body = text[pos + 1:close]
                if '"' not in body and "#" not in body and "[" not in body:
                    parts = body.split()
                    try:
                        arr = np.array(parts, dtype=np.float64)
                    except ValueError:
                        arr = None
                    if arr is not None:
                        toks.append(Token("array", arr, pos))
                        pos = close + 1
                        continue
            vals, end = _array_slow(src, pos)
            if vals and all(isinstance(v, float) for v in vals):
                vals = np.array(vals, dtype=np.float64)
            elif not vals:
                vals = np.zeros(0)
            toks.append(Token("array", vals, pos))
            pos = end
            continue
        if c == "]":
            raise src.error(pos, "unexpected ']' without a matching '['", "]")
        toks.append(Token("word", s, pos))
        pos = m.end()
    return src, toks
