"""The files loss-slam reads and writes, one pydantic model per format, and their JSON Schemas (docs/schemas/).

    from loss_slam_cli import formats
    formats.parse(formats.FeatureManifest, data, path)      # validated model, or a one-line InputError
    formats.landmarks_document(doc), formats.report_document(report)   # writing side: units and frames added

Readers accept files written before units and frames were added to them.
"""

from loss_slam_cli.formats.associations import AssociationsHeader, DetectionAssociation
from loss_slam_cli.formats.detections import DetectionsHeader, FrameRecord
from loss_slam_cli.formats.encoder_model import EncoderModelManifest
from loss_slam_cli.formats.external_detections import ExternalDocument, ExternalFrameRecord, ExternalHeader
from loss_slam_cli.formats.features import FeatureManifest
from loss_slam_cli.formats.landmarks import LandmarksDocument, landmarks_document
from loss_slam_cli.formats.report import SlamReport, report_document
from loss_slam_cli.formats.validation import describe, parse, parse_json

__all__ = [
    "AssociationsHeader", "DetectionAssociation", "DetectionsHeader", "EncoderModelManifest", "ExternalDocument", "ExternalFrameRecord", "ExternalHeader",
    "FeatureManifest", "FrameRecord", "LandmarksDocument", "SlamReport", "describe", "landmarks_document",
    "parse", "parse_json", "report_document",
]
