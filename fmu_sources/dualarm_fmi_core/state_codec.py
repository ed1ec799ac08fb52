"""Exact, safe (de)serialisation of an FMU state for fmi2SerializeFMUstate.

The state is a tree of dicts, lists, tuples, numpy arrays and scalars. It is written as JSON:
Python's float repr round-trips every finite double exactly, and NaN / Infinity are kept, so a
restored state is bit for bit the saved one. Arrays are tagged objects that keep their dtype and
shape. JSON rather than pickle: deserialising bytes handed in by the host must never execute code.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

_ARRAY = "__ndarray__"
_TUPLE = "__tuple__"
_VERSION = 1
_FORMAT = "dualarm-fmu-state"


class StateFormatError(ValueError):
    """The bytes given to fmi2DeSerializeFMUstate are not a state written by this FMU."""


def encode(obj: Any) -> Any:
    """Return a JSON-compatible copy of ``obj`` (arrays tagged, tuples tagged)."""
    if isinstance(obj, np.ndarray):
        return {_ARRAY: obj.tolist(), "dtype": obj.dtype.str, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        for key in obj:
            if not isinstance(key, str):
                raise TypeError(f"state keys must be strings, got {key!r}")
        return {key: encode(value) for key, value in obj.items()}
    if isinstance(obj, tuple):
        return {_TUPLE: [encode(v) for v in obj]}
    if isinstance(obj, list):
        return [encode(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"cannot serialise a state entry of type {type(obj).__name__}")


def decode(obj: Any) -> Any:
    """Inverse of :func:`encode`."""
    if isinstance(obj, dict):
        if _ARRAY in obj:
            return np.array(obj[_ARRAY], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"])
        if _TUPLE in obj:
            return tuple(decode(v) for v in obj[_TUPLE])
        return {key: decode(value) for key, value in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    return obj


def to_bytes(state: Any) -> bytes:
    """Serialise ``state`` (a tree of dicts, lists, tuples, arrays and scalars)."""
    return json.dumps({"format": _FORMAT, "version": _VERSION, "state": encode(state)},
                      allow_nan=True).encode("utf-8")


def from_bytes(data: bytes) -> Any:
    """Deserialise bytes written by :func:`to_bytes`."""
    try:
        doc = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateFormatError(f"serialized FMU state is not valid: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT \
            or doc.get("version") != _VERSION:
        raise StateFormatError("serialized FMU state was not written by a dual-arm FMU "
                               f"(format version {_VERSION})")
    return decode(doc["state"])
