"""A world track's JSON read back (aspace_jax.world.files.read_json): the motion
`write_json` wrote, and a clear refusal of anything else."""

import json

import numpy as np
import pytest

from aspace_jax.world import files
from tests.helpers import planted_walk, world_result


def test_read_json_gives_back_what_write_json_wrote(tmp_path):
    J = planted_walk(T=40)[0]
    files.write_json(tmp_path / "m.json", world_result(J), extra={"model": "walk.npz"})
    m = files.read_json(tmp_path / "m.json")
    np.testing.assert_allclose(m.joints, J, atol=5e-7)  # written to 6 decimals
    assert (m.fps, m.name, m.source) == (30.0, "m", str(tmp_path / "m.json"))


@pytest.mark.parametrize(
    "obj, message",
    [
        ([1, 2], "expected a JSON object"),
        ({"joints": [[[0, 0, 0]] * 15]}, "field 'fps': expected a positive frame rate, got None"),
        ({"fps": True, "joints": [[[0, 0, 0]] * 15]}, "field 'fps'"),
        ({"fps": -30, "joints": [[[0, 0, 0]] * 15]}, "field 'fps'"),
        ({"fps": 30}, "field 'joints': expected T×15×3 numbers \\(metres\\), got missing"),
        (
            {"fps": 30, "joints": [[[0, 0, 0]] * 14]},
            "field 'joints': expected T×15×3 numbers \\(metres\\), got shape \\(1, 14, 3\\)",
        ),
        ({"fps": 30, "joints": [[[0, 0, 0]] * 15, [[0, 0]] * 15]}, "field 'joints': .* got not numbers"),
        ({"fps": 30, "joints": [[["a", 0, 0]] * 15]}, "field 'joints': .* got not numbers"),
        ({"fps": 30, "joints": [[[None, 0, 0]] * 15]}, "field 'joints': holds a non-finite number"),
        ({"fps": 30, "joints": [[[0, 0, 0]] * 15], "joint_names": ["head"]}, "field 'joint_names'"),
    ],
)
def test_read_json_refuses_what_is_not_a_motion(tmp_path, obj, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(obj))
    with pytest.raises(ValueError, match=f"bad.json: {message}"):
        files.read_json(path)


def test_read_json_names_a_file_that_is_not_json_or_missing(tmp_path):
    (tmp_path / "x.json").write_text("{fps: 30")
    with pytest.raises(ValueError, match="x.json: not a JSON file"):
        files.read_json(tmp_path / "x.json")
    with pytest.raises(FileNotFoundError, match="y.json: no such file"):
        files.read_json(tmp_path / "y.json")
