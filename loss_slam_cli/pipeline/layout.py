"""The run folder: the one place that knows what every file of a run is called.

    RUN/
      run.json                  the run's inputs: dataset path, format and options, the resolved config
      config.toml               the same config as TOML (`loss-slam --config RUN/config.toml ...` repeats it)
      features/                 extract: the feature store (feature_store.py)
      segments/                 segment: per-frame cache
      detections.jsonl          segment: open-set detections (detections.py); detections_closed_set.jsonl
      trajectory.tum odometry.tum landmarks.json associations.jsonl report.json map.png      slam's outputs
      map.mcap map.rrd          views (Foxglove, rerun)
      .lock                     held by the one process writing the run
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from loss_slam_cli.feature_store import FEATURES_DIR


@dataclass(frozen=True)
class RunLayout:
    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def inputs(self) -> Path:
        return self.root / "run.json"

    @property
    def config(self) -> Path:
        return self.root / "config.toml"

    @property
    def features(self) -> Path:
        return self.root / FEATURES_DIR

    @property
    def segments(self) -> Path:
        return self.root / "segments"

    @property
    def detections(self) -> Path:
        return self.root / "detections.jsonl"

    @property
    def detections_closed_set(self) -> Path:
        return self.root / "detections_closed_set.jsonl"

    @property
    def trajectory(self) -> Path:
        return self.root / "trajectory.tum"

    @property
    def odometry(self) -> Path:
        return self.root / "odometry.tum"

    @property
    def landmarks(self) -> Path:
        return self.root / "landmarks.json"

    @property
    def associations(self) -> Path:
        return self.root / "associations.jsonl"

    @property
    def report(self) -> Path:
        return self.root / "report.json"

    @property
    def map_png(self) -> Path:
        return self.root / "map.png"

    @property
    def map_mcap(self) -> Path:
        return self.root / "map.mcap"

    @property
    def map_rrd(self) -> Path:
        return self.root / "map.rrd"

    @property
    def lock(self) -> Path:
        return self.root / ".lock"

    def slam_outputs(self) -> list[Path]:
        return [self.trajectory, self.odometry, self.landmarks, self.associations, self.report, self.map_png, self.map_mcap]

    def front_end_outputs(self) -> list[Path]:
        return [self.features, self.segments, self.detections, self.detections_closed_set]


def default_run(dataset_path: Path) -> Path:
    """runs/<dataset name> (a bag file's stem, a folder's name)."""
    return Path("runs") / (dataset_path.stem if dataset_path.is_file() else dataset_path.resolve().name)
