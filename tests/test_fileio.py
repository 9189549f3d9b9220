"""The one writer: results appear whole or not at all, and JSON holds only standard numbers."""

from __future__ import annotations

import json
import math

import pytest

from a2j.fileio import atomic_write, write_json_atomic


def test_a_failed_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "result.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(path, "w") as f:
        f.write("half of the new")
        raise RuntimeError("crash mid-write")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["result.txt"]  # no temporary left behind


def test_json_refuses_non_finite_numbers_by_name(tmp_path):
    path = tmp_path / "m.json"
    with pytest.raises(ValueError, match=r"m\.json: refusing to write a non-finite number"):
        write_json_atomic(path, {"mean": math.nan})
    assert not path.exists()


def test_undefined_metrics_are_written_as_null(tmp_path):
    path = tmp_path / "m.json"
    write_json_atomic(path, {"mean": 3.5, "per_joint": {"a": 1.0, "b": math.nan}, "rows": [math.nan, 2]},
                      undefined_as_null=True)
    assert json.loads(path.read_text()) == {"mean": 3.5, "per_joint": {"a": 1.0, "b": None}, "rows": [None, 2]}
    with pytest.raises(ValueError):  # an infinity is not "undefined": still refused
        write_json_atomic(path, {"x": math.inf}, undefined_as_null=True)
