"""formats.parse: the first problem of a document as one line naming the file, where and the key."""

from __future__ import annotations

import pytest

from loss_slam_cli import formats
from loss_slam_cli.feature_store import FeatureStore
from loss_slam_cli.errors import InputError

FRAME = {"frame_index": 0, "timestamp": 1.0, "objects": [{
    "latent": [1.0, 0.0], "pixel": [1.0, 2.0], "bbox": [0, 0, 4, 4], "area": 16,
    "bearing": [0.0, 0.0, 1.0], "range": 1.0, "point": [0.0, 0.0, 1.0]}]}


def bad_frame(**changes):
    obj = {**FRAME["objects"][0], **changes}
    return {**FRAME, "objects": [obj]}


@pytest.mark.parametrize("frame, expected", [
    (bad_frame(bearing=[0.0, 1.0]), "line 3: objects[0].bearing: should have at least 3 items, not 2"),
    (bad_frame(range="far"), 'line 3: objects[0].range: input should be a valid number (got "far")'),
    (bad_frame(latent=[float("nan"), 1.0]), "line 3: objects[0].latent[0]: must be a finite number, not nan"),
    (bad_frame(area=True), "line 3: objects[0].area: input should be a valid integer (got true)"),
    ({**FRAME, "objects": "abc"}, 'line 3: objects: input should be a valid list (got "abc")'),
    ({"timestamp": 1.0, "objects": []}, "line 3: frame_index: required key is missing"),
    ({**FRAME, "colour": 1}, "line 3: colour: unknown key"),
])
def test_frame_line_errors(frame, expected):
    with pytest.raises(InputError) as err:
        formats.parse(formats.FrameRecord, frame, "run/detections.jsonl", "line 3")
    assert str(err.value) == f"run/detections.jsonl: {expected}"


def test_good_frame_line_and_more_problems_counted():
    assert formats.parse(formats.FrameRecord, FRAME, "d").objects[0].range == 1.0
    with pytest.raises(InputError, match=r"\(\+1 more problems\)"):
        formats.parse(formats.FrameRecord, bad_frame(range="far", area=-1), "d")


@pytest.mark.parametrize("manifest, expected", [
    ("[]", "a JSON list, not an object"),
    ('{"frames": "abc"}', 'frames: input should be a valid list (got "abc")'),
    ('{"frames": [0, 1], "timestamps": [0.0]}', "2 frames but 1 timestamps"),
    ('{"dataset": {"format": "tum"}}', "dataset.path: required key is missing"),
    ('{"format": "other"}', "format: input should be 'loss-slam features'"),
])
def test_feature_manifest_errors(tmp_path, manifest, expected):
    (tmp_path / "features").mkdir()
    (tmp_path / "features" / "manifest.json").write_text(manifest)
    with pytest.raises(InputError) as err:
        FeatureStore(tmp_path).read_manifest()
    assert "manifest.json: " in str(err.value) and expected in str(err.value) and "\n" not in str(err.value)


def test_landmarks_document_adds_units_and_checks():
    doc = {"schema": "loss-slam/landmarks", "version": 1, "backend": "em", "latent_dim": 2, "landmarks": []}
    out = formats.landmarks_document(doc)
    assert out["units"]["position"] == "m" and "world" in out["coordinate_frames"]["position"]
    with pytest.raises(InputError, match="landmarks.json: latent_dim"):
        formats.landmarks_document({**doc, "latent_dim": "two"})


def test_report_document_says_complete():
    report = {"backend": "em", "odometry": "dataset", "keyframes": {"total": 3, "used": 3}, "landmarks": 2}
    out = formats.report_document(report)
    assert out["schema"] == "loss-slam/slam-report" and out["complete"] is True and out["units"]["*_ms"] == "ms"
    assert formats.report_document(report, complete=False)["complete"] is False
    with pytest.raises(InputError, match="report.json: keyframes.used"):
        formats.report_document({**report, "keyframes": {"total": 3, "used": -1}})
