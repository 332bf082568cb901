"""`loss-slam batch`: the whole pipeline (front end where needed, then the back end) over many recordings,
one unit per recording (a Ray task with `--ray`), each into its own run folder RUNS/<name>/.

A recording is done when its run holds report.json and BATCH_DONE with the same key (dataset path + config):
a second batch skips it; a half-done one resumes inside its stages (extract and segment keep their frames)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import Config
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.batch_done import BatchDone
from loss_slam_cli.formats.validation import parse
from loss_slam_cli.pipeline.layout import RunLayout

BATCH_DONE = "batch_done.json"


@dataclass(frozen=True, eq=False)  # one unit per object (the config is not hashable)
class Recording:
    dataset: Path
    run: Path
    cfg: Config

    @property
    def name(self) -> str:
        return str(self.dataset)

    @property
    def key(self) -> str:
        doc = {"dataset": str(self.dataset.resolve()), "config": dataclasses.asdict(self.cfg)}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def finished(recording: Recording) -> dict[str, Any] | None:
    """The stored summary of a recording done with the same inputs, else None (a marker that does not read
    as formats.BatchDone, e.g. damaged, means not done: the recording runs again)."""
    path = recording.run / BATCH_DONE
    try:
        doc = parse(BatchDone, json.loads(path.read_text()), path)
    except (OSError, ValueError, InputError):
        return None
    ok = doc.key == recording.key and RunLayout(recording.run).report.is_file()
    return doc.summary.model_dump() if ok else None


def run_recording(_: None, recording: Recording) -> dict[str, Any]:
    """One recording through `loss-slam slam`'s pipeline; returns its summary (also kept in RUN/BATCH_DONE)."""
    from loss_slam_cli.pipeline.run_inputs import record_inputs
    from loss_slam_cli.pipeline.slam_run import run_slam
    from loss_slam_cli.run_lock import RunLock

    layout = RunLayout(recording.run)
    stages = ["slam"] if recording.cfg.slam.detections else ["extract", "segment", "slam"]
    with RunLock(layout.root):  # a `loss-slam slam` into the same run folder meanwhile is refused, and vice versa
        outcome = run_slam(
            recording.dataset, layout.root, recording.cfg, progress=False,
            on_ready=lambda fmt: record_inputs(layout, recording.dataset, fmt, recording.cfg, stages),
        )
        report = outcome.report
        ape = report.get("ape_vs_groundtruth", {}).get("estimate", {})
        summary = {
            "keyframes": report["keyframes"]["used"],
            "landmarks": report["landmarks"],
            "ape_unaligned_m": ape.get("unaligned_rmse_m"),
            "run": str(layout.root),
        }
        write_text_atomic(layout.root / BATCH_DONE, json.dumps({"key": recording.key, "summary": summary}, indent=1) + "\n")
    return summary
