"""The plain-data codec: the only way values cross between the grader and student code.

Arguments and results are turned into JSON text, and JSON holds nothing but numbers,
strings, booleans, null, lists and string-keyed objects.  So whatever a student's
function returns, the grader receives fresh numbers: an object whose ``__eq__`` always
says True, a float subclass, an array subclass that lies about its values, all of these
either become their plain numbers or are refused with a message.  Nothing is pickled,
so nothing the student sends is executed in the grader.

Encoding (tags are one-key objects, plain dicts are wrapped so they cannot collide):

=================  ============================================================
value              JSON
=================  ============================================================
None, bool, int,   themselves
str
finite float       a number
NaN, +-inf         ``{"__float__": "nan" | "inf" | "-inf"}``
tuple              ``{"__tuple__": [...]}``
list               ``[...]``
dict (str keys)    ``{"__dict__": {...}}``
numpy array        ``{"__ndarray__": [flat values], "dtype": "float64", "shape": [...]}``
numpy scalar       the Python number it holds
=================  ============================================================
"""

from __future__ import annotations

import json
import math

import numpy as np

# dtypes allowed inside an encoded array: numbers and booleans only.
_DTYPE_KINDS = "biuf"
MAX_DEPTH = 64


class CodecError(ValueError):
    """A value that is not plain data (or a malformed message)."""


def _float(x: float):
    if math.isfinite(x):
        return x
    return {"__float__": "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")}


def to_plain(value, depth: int = 0):
    """``value`` as JSON-compatible plain data, or :class:`CodecError` naming what is not."""
    if depth > MAX_DEPTH:
        raise CodecError("value is nested too deeply")
    # Exact type checks first: a subclass of int/float/str is converted to the base
    # value it holds, so its overridden methods never reach the grader.
    if value is None or isinstance(value, (bool, np.bool_)):
        return None if value is None else bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _float(float(value))
    if isinstance(value, str):
        return str(value)
    if isinstance(value, np.ndarray):
        arr = np.asarray(value).view(np.ndarray)
        if arr.dtype.kind not in _DTYPE_KINDS:
            raise CodecError(f"an array of dtype {arr.dtype} is not plain data "
                             "(use an array of numbers)")
        flat = arr.reshape(-1).tolist()
        if arr.dtype.kind == "f":
            flat = [_float(x) for x in flat]
        return {"__ndarray__": flat, "dtype": str(arr.dtype), "shape": list(arr.shape)}
    if isinstance(value, tuple):
        return {"__tuple__": [to_plain(v, depth + 1) for v in value]}
    if isinstance(value, list):
        return [to_plain(v, depth + 1) for v in value]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise CodecError(f"dict keys must be strings, got a key of type "
                                 f"{type(k).__name__}")
            out[str(k)] = to_plain(v, depth + 1)
        return {"__dict__": out}
    raise CodecError(f"a value of type {type(value).__name__} is not plain data: return "
                     "numbers, numpy arrays, lists, tuples or dicts of them")


def _decode_float(x, allow_bool: bool = False):
    if isinstance(x, dict) and set(x) == {"__float__"}:
        return {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}[x["__float__"]]
    if (isinstance(x, bool) and not allow_bool) or not isinstance(x, (int, float)):
        raise CodecError(f"malformed array element {x!r}")
    return x


def from_plain(data, depth: int = 0):
    """Inverse of :func:`to_plain`; raises :class:`CodecError` on anything malformed."""
    if depth > MAX_DEPTH:
        raise CodecError("value is nested too deeply")
    if data is None or isinstance(data, (bool, int, float, str)):
        return data
    if isinstance(data, list):
        return [from_plain(v, depth + 1) for v in data]
    if isinstance(data, dict):
        if set(data) == {"__float__"}:
            try:
                return _decode_float(data)
            except (KeyError, TypeError):
                raise CodecError(f"malformed float {data!r}") from None
        if set(data) == {"__tuple__"} and isinstance(data["__tuple__"], list):
            return tuple(from_plain(v, depth + 1) for v in data["__tuple__"])
        if set(data) == {"__dict__"} and isinstance(data["__dict__"], dict):
            return {str(k): from_plain(v, depth + 1) for k, v in data["__dict__"].items()}
        if set(data) == {"__ndarray__", "dtype", "shape"}:
            dtype = np.dtype(str(data["dtype"]))
            if dtype.kind not in _DTYPE_KINDS:
                raise CodecError(f"array dtype {dtype} not allowed")
            shape = tuple(int(s) for s in data["shape"])
            flat = [_decode_float(x, dtype.kind == "b") for x in data["__ndarray__"]]
            if any(s < 0 for s in shape) or math.prod(shape) != len(flat):
                raise CodecError(f"array of shape {shape} cannot hold {len(flat)} values")
            return np.array(flat, dtype=dtype).reshape(shape)
    raise CodecError(f"malformed message element of type {type(data).__name__}")


def dumps(value) -> bytes:
    """``value`` as UTF-8 JSON bytes (strict JSON: no NaN literals)."""
    return json.dumps(to_plain(value), allow_nan=False, separators=(",", ":")).encode()


def loads(raw: bytes):
    """Inverse of :func:`dumps`."""
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CodecError(f"malformed message: {exc}") from None
    return from_plain(data)


def roundtrip(value):
    """``value`` after a trip through the codec, as the sandbox would deliver it."""
    return loads(dumps(value))
