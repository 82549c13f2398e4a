"""Files written whole: the old file or the new one, never a part, nothing left beside it."""

import json

import numpy as np
import pytest

from safe_rmm.files import write_atomic, write_json


def test_a_json_record_replaces_the_old_one_whole(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"a": 1})
    write_json(path, {"a": [1.5, 2]})
    assert json.loads(path.read_text()) == {"a": [1.5, 2]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_write_that_fails_half_way_keeps_the_old_file_and_leaves_nothing(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"kept": True})
    before = path.read_bytes()

    def half(tmp):
        tmp.write_text('{"kept": fal')
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(path, half)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_a_payload_json_cannot_write_touches_nothing(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"kept": True})
    before = path.read_bytes()
    with pytest.raises(TypeError):
        write_json(path, {"bad": object()})
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_any_writer_e_g_numpy_archives(tmp_path):
    path = tmp_path / "a.npz"

    def save(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, x=np.arange(3))

    assert write_atomic(path, save) == path
    with np.load(path) as data:
        assert data["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]
