"""Strict-JSON values: NaN and infinities as null, numpy types as Python ones."""

from __future__ import annotations

import json

import numpy as np

from recovery.json_safe import json_safe


def test_json_safe_gives_strict_json():
    value = {"a": float("nan"), "b": [np.float32(1.5), float("inf"), -np.inf],
             "c": np.array([[1, 2]]), 3: (np.int64(4), np.bool_(True))}
    out = json_safe(value)
    assert out == {"a": None, "b": [1.5, None, None], "c": [[1, 2]], "3": [4, True]}
    json.dumps(out, allow_nan=False)   # would raise on NaN / inf
