"""Convert values to strict JSON: numpy scalars and arrays to Python types, NaN/±inf to null.

Convention (also for the MCAP messages): a non-finite float is written as ``null``; the caller
that needs to tell NaN from inf adds a flag field next to it.
"""

from __future__ import annotations

import json
import math
from typing import Any

import orjson


def to_jsonable(value: Any) -> Any:
    """A structure of dict/list/str/int/float/bool/None equal to ``value``, non-finite → None."""
    return _walk(value, "", [])


def dumps(value: Any, **kwargs: Any) -> str:
    """Strict JSON text of ``value`` (``allow_nan=False`` after :func:`to_jsonable`)."""
    return json.dumps(to_jsonable(value), allow_nan=False, **kwargs)


def _walk(value: Any, path: str, bad: list[str]) -> Any:
    if isinstance(value, dict):
        return {str(k): _walk(v, f"{path}.{k}" if path else str(k), bad) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_walk(v, f"{path}[{i}]", bad) for i, v in enumerate(value)]
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):              # np.float64 too (a float subclass)
        f = float(value)
        if math.isfinite(f):
            return f
        bad.append(path)
        return None
    if type(value).__module__ == "numpy":     # numpy is imported only by who hands it values
        import numpy as np                    # (the log-writer process starts without it)

        if isinstance(value, np.ndarray):
            return _walk(value.tolist(), path, bad)
        if isinstance(value, (np.bool_, np.integer, np.floating)):
            return _walk(value.item(), path, bad)
    return value


#: orjson's options for telemetry messages: numpy values natively, non-str keys as text
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def encode_finite(payload: dict[str, Any]) -> bytes:
    """:func:`encode_message` of a message whose caller knows every float in it to be finite
    and every key to be a string (the log's cycle messages, checked a column window or a row
    at a time: :class:`telemetry.cycle_rows.CycleMessages`): the same bytes, without the search
    for ``null`` and the non-string keys' option, each a cost on every message."""
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


def encode_message(payload: dict[str, Any]) -> bytes:
    """Strict JSON bytes of a telemetry message; non-finite floats become null and their paths
    are listed under ``_nonfinite``.

    Fast path: orjson (shortest round-trip float text, numpy arrays and scalars natively). orjson
    writes NaN/inf as ``null`` without telling, so an output that contains ``null`` at all is
    re-encoded through the walk, which records the paths of the non-finite floats (a genuine
    ``None`` in the payload takes the slow path too, and gets no flag)."""
    data = orjson.dumps(payload, option=_OPTIONS)
    if data.find(b"null") < 0:         # (not ``in``: it first tries the needle as an int)
        return data
    bad: list[str] = []
    obj = _walk(payload, "", bad)
    if bad:
        obj["_nonfinite"] = bad
    return orjson.dumps(obj)
