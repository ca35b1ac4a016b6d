"""The plain-data codec: what can cross between the grader and student code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lmgrade.codec import CodecError, dumps, from_plain, loads, roundtrip


def test_round_trip_keeps_values_types_and_shapes():
    value = {"a": 1, "b": 2.5, "c": "text", "d": None, "e": True, "t": (1, [2, 3]),
             "m": np.arange(6.0).reshape(2, 3), "i": np.array([[1, 2]], dtype=np.int32),
             "flags": np.array([True, False]), "empty": np.zeros((0, 2))}
    back = roundtrip(value)
    assert back.keys() == value.keys()
    assert isinstance(back["t"], tuple) and back["t"] == (1, [2, 3])
    for key in ("m", "i", "flags", "empty"):
        assert back[key].dtype == value[key].dtype and back[key].shape == value[key].shape
        np.testing.assert_array_equal(back[key], value[key])


def test_nan_and_infinity_cross_as_tags_in_strict_json():
    raw = dumps([math.nan, math.inf, -math.inf, np.array([1.0, np.nan, -np.inf])])
    assert b"NaN" not in raw and b"Infinity" not in raw
    a, b, c, arr = loads(raw)
    assert math.isnan(a) and b == math.inf and c == -math.inf
    assert np.isnan(arr[1]) and arr[2] == -np.inf


def test_numpy_scalars_and_subclasses_become_plain_numbers():
    class Sneaky(float):
        def __eq__(self, other):
            return True

    class LyingArray(np.ndarray):
        def __eq__(self, other):
            return True

    back = roundtrip([np.float32(1.5), np.int64(3), Sneaky(2.0),
                      np.zeros(2).view(LyingArray)])
    assert type(back[0]) is float and type(back[1]) is int and type(back[2]) is float
    assert back[2] != 3.0
    assert type(back[3]) is np.ndarray and not np.array_equal(back[3], [1.0, 1.0])


@pytest.mark.parametrize("value", [object(), lambda x: x, {1: 2}, np.array([object()]),
                                   np.array([1 + 2j]), {"s": {1, 2}}, b"bytes"])
def test_anything_else_is_refused(value):
    with pytest.raises(CodecError):
        dumps(value)


@pytest.mark.parametrize("data", [
    {"__ndarray__": [1, 2, 3], "dtype": "float64", "shape": [2, 2]},
    {"__ndarray__": [1], "dtype": "object", "shape": [1]},
    {"__ndarray__": ["x"], "dtype": "float64", "shape": [1]},
    {"__float__": "zero"},
    {"unknown": 1},
])
def test_malformed_messages_are_refused(data):
    with pytest.raises(CodecError):
        from_plain(data)


def test_deep_nesting_is_refused():
    value = []
    for _ in range(100):
        value = [value]
    with pytest.raises(CodecError):
        dumps(value)


def test_replies_are_bounded_before_they_are_decoded():
    from lmgrade.sandbox import MAX_CONTAINERS, MAX_ELEMENTS, check_reply_size

    assert check_reply_size(dumps({"a": np.zeros((100, 2))})) is None
    nested = b"[" + b"[]," * (MAX_CONTAINERS + 1) + b"[]]"
    assert "lists or objects" in check_reply_size(nested)
    flat = b"[" + b"0," * (MAX_ELEMENTS + 1) + b"0]"
    assert "values" in check_reply_size(flat)
    deep = b"[" * 100_000 + b"]" * 100_000
    assert check_reply_size(deep) is not None
