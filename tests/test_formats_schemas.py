"""docs/schemas/ is what the format models give, and every file the program writes validates against it
(with jsonschema, an implementation independent of the pydantic models the schemas come from)."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import jsonschema
import pytest

from loss_slam_cli import formats
from loss_slam_cli.config import SimConfig
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.schemas import schema_text, schemas
from loss_slam_cli.models import shipped_weights
from loss_slam_cli.sim.generate import generate

DOCS = Path(__file__).resolve().parents[1] / "docs" / "schemas"


def validator(name: str) -> jsonschema.Draft202012Validator:
    schema = json.loads((DOCS / f"{name}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_published_schemas_are_up_to_date():
    expected = schemas()
    assert sorted(p.name for p in DOCS.glob("*.schema.json")) == sorted(expected)
    for name, schema in expected.items():
        assert (DOCS / name).read_text() == schema_text(schema), f"{name} is stale: python -m loss_slam_cli.formats.schemas"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A real run of the whole pipeline: sim, extract, segment, slam."""
    root = tmp_path_factory.mktemp("schemas")
    data = root / "room"
    generate(data, SimConfig(seed=5, frames=12, width=160, height=120, objects=8))
    run = root / "run"
    config = root / "fast.toml"
    config.write_text('[extract]\nencoder = "classic"\npreset = "fast"\nevery = 1\n[segment]\npreset = "fast"\n')
    for args in (["extract", data, "--out", run, "--no-progress"], ["segment", run, "--no-progress"],
                 ["slam", data, "--run", run, "--no-progress"]):
        r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "--config", config, *map(str, args)],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    return data, run


def _errors(v: jsonschema.Draft202012Validator, doc) -> list[str]:
    return [e.message for e in v.iter_errors(doc)]


def test_detections_files_validate(run):
    data, run_dir = run
    v = validator("detections")
    for path in (run_dir / "detections.jsonl", data / "detections_oracle.jsonl"):
        lines = path.read_text().splitlines()
        header = json.loads(lines[0])
        assert header["units"]["range"] == "m" and "camera optical frame" in header["coordinate_frames"]["point"]
        for line in lines:
            assert _errors(v, json.loads(line)) == []


def test_feature_manifest_landmarks_and_report_validate(run):
    _, run_dir = run
    manifest = json.loads((run_dir / "features" / "manifest.json").read_text())
    assert _errors(validator("features-manifest"), manifest) == []
    landmarks = json.loads((run_dir / "landmarks.json").read_text())
    assert landmarks["landmarks"] and _errors(validator("landmarks"), landmarks) == []
    report = json.loads((run_dir / "report.json").read_text())
    assert _errors(validator("slam-report"), report) == []
    lines = [json.loads(line) for line in (run_dir / "associations.jsonl").read_text().splitlines()]
    assert len(lines) > 1 and lines[0]["units"]["timestamp"] == "s"
    assert all(_errors(validator("associations"), line) == [] for line in lines)
    assert _errors(validator("run"), json.loads((run_dir / "run.json").read_text())) == []
    # the writing side the pipeline calls: units and frames added, still valid
    explained = formats.landmarks_document(landmarks)
    assert explained["units"]["position"] == "m" and _errors(validator("landmarks"), explained) == []
    full = formats.report_document({k: v for k, v in report.items() if k not in ("schema", "version")})
    assert full["complete"] is True and full["schema"] == "loss-slam/slam-report"
    assert _errors(validator("slam-report"), full) == []


def test_a_wrong_document_fails_both_the_schema_and_the_model(run):
    _, run_dir = run
    landmarks = json.loads((run_dir / "landmarks.json").read_text())
    landmarks["landmarks"][0]["position"] = [1.0, 2.0]
    assert _errors(validator("landmarks"), landmarks)
    with pytest.raises(InputError, match=r"landmarks\[0\]\.position"):
        formats.parse(formats.LandmarksDocument, landmarks, "landmarks.json")


def test_shipped_encoder_manifest_validates():
    manifest = json.loads(shipped_weights("tiny_dino").with_suffix(".json").read_text())
    assert _errors(validator("encoder-model"), manifest) == []


def test_dumped_config_validates():
    r = subprocess.run([sys.executable, "-m", "loss_slam_cli", "dump-config"], capture_output=True, text=True)
    assert r.returncode == 0
    v = validator("config")
    assert _errors(v, tomllib.loads(r.stdout)) == []
    assert _errors(v, {"sim": {"seed": -1}}) and _errors(v, {"slam": {"no_such_key": 1}})


def test_external_detections_example_validates():
    v = validator("external-detections")
    header = {"schema": "loss-slam/external-detections", "version": 1, "num_classes": 3, "class_names": ["a", "b", "c"]}
    frame = {"frame_index": 2, "objects": [{"class_id": 1, "score": 0.9, "bbox": [1, 2, 30, 40]},
                                           {"class_id": 0, "mask": {"size": [4, 4], "counts": [3, 5, 8]}}]}
    assert _errors(v, header) == [] and _errors(v, frame) == []
    assert _errors(v, {**header, "frames": [frame]}) == []
    assert _errors(v, {"frame_index": 2, "objects": [{"class_id": -1, "bbox": [1, 2, 3, 4]}]})
