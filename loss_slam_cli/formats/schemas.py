"""The published JSON Schemas (docs/schemas/*.schema.json), generated from the format models.

    python -m loss_slam_cli.formats.schemas docs/schemas     # rewrite them after changing a model

tests/test_formats_schemas.py fails when a file there is not what the models give.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.formats import associations, detections, landmarks, report
from loss_slam_cli.formats.associations import AssociationsHeader, DetectionAssociation
from loss_slam_cli.formats.config_sections import section_model
from loss_slam_cli.formats.detections import DetectionsHeader, FrameRecord
from loss_slam_cli.formats.encoder_model import EncoderModelManifest
from loss_slam_cli.formats.external_detections import ExternalDocument, ExternalFrameRecord, ExternalHeader
from loss_slam_cli.formats.features import FeatureManifest
from loss_slam_cli.formats.landmarks import LandmarksDocument
from loss_slam_cli.formats.report import SlamReport
from loss_slam_cli.formats.run_record import RunRecord

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _schema(model: type[BaseModel]) -> dict[str, Any]:
    return model.model_json_schema(by_alias=True, mode="validation")


def _units(units: dict[str, str], frames: dict[str, str]) -> str:
    return (" Units: " + "; ".join(f"{k}: {v}" for k, v in units.items()) + ". Frames: "
            + "; ".join(f"{k}: {v}" for k, v in frames.items()) + ".")


def _lines(name: str, title: str, description: str, **kinds: type[BaseModel]) -> dict[str, Any]:
    """A JSON Lines format: each line is one of `kinds` (the description says which line is which)."""
    defs: dict[str, Any] = {}
    for kind, model in kinds.items():
        schema = _schema(model)
        defs.update(schema.pop("$defs", {}))
        defs[kind] = schema
    return {"$schema": DRAFT, "title": title, "description": description,
            "$defs": defs, "anyOf": [{"$ref": f"#/$defs/{k}"} for k in kinds]}


def _document(name: str, model: type[BaseModel], description: str) -> dict[str, Any]:
    schema = _schema(model)
    return {"$schema": DRAFT, **schema,
            "description": description + ("\n\n" + schema["description"] if schema.get("description") else "")}


def _config() -> dict[str, Any]:
    from dataclasses import fields

    from loss_slam_cli.config import Config

    props, defs = {}, {}
    for f in fields(Config):
        schema = _schema(section_model(f.name, f.default_factory))  # type: ignore[arg-type]
        defs[schema["title"]] = schema
        props[f.name] = {"$ref": f"#/$defs/{schema['title']}"}
    return {"$schema": DRAFT, "title": "loss-slam config (TOML, --config FILE)",
            "description": "Every section is optional and so is every key in it (the defaults: loss-slam dump-config).",
            "type": "object", "additionalProperties": False, "properties": props, "$defs": _optional_keys(defs)}


def _optional_keys(defs: dict[str, Any]) -> dict[str, Any]:
    for schema in defs.values():
        schema.pop("required", None)
    return defs


def schemas() -> dict[str, dict[str, Any]]:
    """File name -> JSON Schema, one per format loss-slam reads or writes."""
    docs = {
        "detections": _lines(
            "detections", "loss-slam/detections v1 (JSON Lines)",
            "Line 1 is a `header`, every next line a `frame` (one keyframe's detections)."
            + _units(detections.UNITS, detections.COORDINATE_FRAMES),
            header=DetectionsHeader, frame=FrameRecord),
        "external-detections": _lines(
            "external-detections", "loss-slam/external-detections v1 (JSON Lines, or one JSON document)",
            "The closed-set baseline's input (docs/segment.md). JSON Lines: an optional `header` line, then `frame` "
            "lines; or one `document` holding the header's keys and a `frames` list.",
            header=ExternalHeader, frame=ExternalFrameRecord, document=ExternalDocument),
        "features-manifest": _document("features-manifest", FeatureManifest, "RUN/features/manifest.json, written by extract."),
        "landmarks": _document("landmarks", LandmarksDocument, "RUN/landmarks.json, written by slam."
                                + _units(landmarks.UNITS, landmarks.COORDINATE_FRAMES)),
        "associations": _lines(
            "associations", "loss-slam/associations v1 (JSON Lines)",
            "RUN/associations.jsonl, written by slam. Line 1 is a `header`, every next line a `detection`: what became "
            "of one object of detections.jsonl (its landmark in landmarks.json, the gates, mixture weights)."
            + _units(associations.UNITS, associations.COORDINATE_FRAMES),
            header=AssociationsHeader, detection=DetectionAssociation),
        "slam-report": _document("slam-report", SlamReport, "RUN/report.json, written by slam (open-ended)."
                                   + _units(report.UNITS, report.COORDINATE_FRAMES)),
        "encoder-model": _document("encoder-model", EncoderModelManifest,
                                   "<weights>.json beside a ViT trained by train-encoder (and the shipped models)."),
        "run": _document("run", RunRecord, "RUN/run.json, written by the first stage of a run: the dataset and the "
                         "resolved settings of each stage run so far (each section as in the config)."),
        "config": _config(),
    }
    return {f"{name}.schema.json": schema for name, schema in docs.items()}


def schema_text(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True) + "\n"


def write_schemas(folder: str | Path) -> list[Path]:
    out = []
    for name, schema in schemas().items():
        path = Path(folder) / name
        write_text_atomic(path, schema_text(schema))
        out.append(path)
    return out


if __name__ == "__main__":
    for p in write_schemas(sys.argv[1] if len(sys.argv) > 1 else "docs/schemas"):
        print(p)
