import json

import numpy as np
import pytest

from loss_slam_cli.detections import Detection, FrameDetections, read_detections, write_detections
from loss_slam_cli.errors import InputError


def make_frames():
    rng = np.random.default_rng(1)
    frames = []
    for i in range(3):
        objs = []
        for j in range(i):
            lat = rng.normal(size=8)
            lat /= np.linalg.norm(lat)
            b = rng.normal(size=3)
            b /= np.linalg.norm(b)
            objs.append(Detection(lat, (10.5, 20.25), (1, 2, 30, 40), 1200, b, 2.5, b * 2.5, 0.01, j, 0.4, gt_object_id=j))
        frames.append(FrameDetections(i, 100.0 + i * 0.2, objs, (320, 240)))
    return frames


def test_roundtrip(tmp_path):
    path = tmp_path / "d.jsonl"
    frames = make_frames()
    write_detections(path, frames, 8, "oracle", world_seed=3)
    back = read_detections(path)
    assert back.latent_dim == 8 and back.header["world_seed"] == 3
    assert [len(f.objects) for f in back.frames] == [0, 1, 2]
    o, o2 = back.frames[2].objects[1], frames[2].objects[1]
    np.testing.assert_allclose(o.latent, o2.latent, atol=1e-6)
    np.testing.assert_allclose(o.point, o2.point, atol=1e-6)
    assert o.gt_object_id == 1 and o.bbox == (1, 2, 30, 40)


def test_malformed_lines_are_named(tmp_path):
    path = tmp_path / "d.jsonl"
    write_detections(path, make_frames(), 8, "oracle")
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + ['{"frame_index": 5}']) + "\n")
    with pytest.raises(InputError, match="line 3"):
        read_detections(path)
    head = json.loads(lines[0])
    head["latent_dim"] = 4
    path.write_text("\n".join([json.dumps(head)] + lines[1:]) + "\n")
    with pytest.raises(InputError, match="latent of length 8"):
        read_detections(path)
    path.write_text("not json\n")
    with pytest.raises(InputError, match="line 1"):
        read_detections(path)
