"""JSON as the stages write it: strict (no NaN or Infinity), numpy values, atomic."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from poseidon.core.io import read_json, write_json


def _strict(path):
    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_nan_and_infinity_become_null_at_any_depth(tmp_path):
    data = {
        "s": float("nan"),
        "pair": [1.0, math.inf],
        "nested": {"v": np.float32("nan"), "arr": np.array([0.5, -np.inf])},
        "ok": np.float64(2.5),
    }
    doc = _strict(write_json(tmp_path / "a.json", data))
    assert doc == {"s": None, "pair": [1.0, None], "nested": {"v": None, "arr": [0.5, None]},
                   "ok": 2.5}  # fmt: skip


def test_a_failed_write_leaves_the_old_file_whole(tmp_path):
    path = write_json(tmp_path / "a.json", {"v": 1})
    with pytest.raises(TypeError):
        write_json(path, {"v": object()})
    assert read_json(path) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]
