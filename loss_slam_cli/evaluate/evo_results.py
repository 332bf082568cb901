"""`--save-results FILE.zip`: an evaluation in evo's result-file layout, so `evo_res FILE.zip` and
`evo.tools.file_interface.load_res_file` read it.

The zip holds info.json (title, ref_name, est_name, label), stats.json (rmse, mean, median, std, min, max,
sse), one .npy per array (error_array, timestamps, seconds_from_start, distances_from_start, distances, and
alignment_transformation_sim3 when aligned) and the two trajectories as TUM text, as `evo_ape --save_results`
writes them. Written here with zipfile and numpy (evo is not a run-time dependency).
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.evaluate.evaluation import EvalOptions, EvaluationResult, MetricResult
from loss_slam_cli.evaluate.metrics import PoseRelation
from loss_slam_cli.trajectory import format_tum

# evo's PoseRelation values and unit names, as its titles and labels spell them
_EVO_RELATION = {
    PoseRelation.FULL: "full transformation",
    PoseRelation.TRANSLATION: "translation part",
    PoseRelation.ROTATION_PART: "rotation part",
    PoseRelation.ROTATION_ANGLE_RAD: "rotation angle in radians",
    PoseRelation.ROTATION_ANGLE_DEG: "rotation angle in degrees",
    PoseRelation.POINT_DISTANCE: "point distance",
    PoseRelation.POINT_DISTANCE_RATIO: "point distance error ratio",
}
_EVO_DELTA_UNIT = {"f": "frames", "m": "m", "d": "deg", "r": "rad"}


def _unit(metric: MetricResult) -> str:
    return metric.unit or "unit-less"


def _title(metric: MetricResult, result: EvaluationResult, options: EvalOptions) -> str:
    relation = _EVO_RELATION[metric.pose_relation]
    if metric.metric == "APE":
        title = f"APE w.r.t. {relation} ({_unit(metric)})"
    else:
        pairs = "using all pairs" if options.all_pairs else "using consecutive pairs"
        delta = f"{options.delta:g}"
        title = f"RPE w.r.t. {relation} ({_unit(metric)})\nfor delta = {delta} ({_EVO_DELTA_UNIT[options.delta_unit.value]}) {pairs}"
    method = result.alignment.method
    title += {
        "se3": "\n(with SE(3) Umeyama alignment)",
        "sim3": "\n(with Sim(3) Umeyama alignment)",
        "scale": "\n(scale corrected)",
        "none": "\n(not aligned)",
    }.get(method, "")
    if method in ("origin", "scale+origin"):
        title += "\n(with origin alignment)"
    return title


def _path_lengths(positions: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array))
    return buffer.getvalue()


def result_zip(
    metric: MetricResult, result: EvaluationResult, options: EvalOptions, ref_name: str, est_name: str
) -> bytes:
    """The zip's bytes for one metric of one estimate."""
    reference = result.association.reference
    estimate = result.aligned_estimate
    if metric.pairs is not None:  # RPE: the poses of the pairs' later ends, and the first pose for plotting
        ids = np.concatenate([[0], metric.pairs[:, 1]])
        reference, estimate = reference.subset(ids), estimate.subset(ids)
    arrays = {"error_array": metric.errors}
    stamps = estimate.timestamps
    first = 1 if metric.pairs is not None else 0
    arrays["seconds_from_start"] = (stamps - stamps[0])[first:]
    arrays["timestamps"] = stamps[first:]
    arrays["distances_from_start"] = _path_lengths(reference.positions)[first:]
    arrays["distances"] = _path_lengths(estimate.positions)[first:]
    if result.alignment.method != "none":
        arrays["alignment_transformation_sim3"] = result.alignment.matrix
    info = {
        "title": _title(metric, result, options),
        "ref_name": ref_name,
        "est_name": est_name,
        "label": f"{metric.metric} ({_unit(metric)})",
    }
    stats = {k: v for k, v in metric.statistics.as_dict().items() if k != "count"}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("info.json", json.dumps(info))
        archive.writestr("stats.json", json.dumps(stats))
        for name, array in arrays.items():
            archive.writestr(f"{name}.npy", _npy(array))
        for name, trajectory in ((ref_name, reference), (est_name, estimate)):
            archive.writestr(f"{name}.tum", format_tum(trajectory))
    return buffer.getvalue()


def _member(name: str) -> str:
    """A trajectory's name in the zip: its file name, as evo_ape names it."""
    return Path(name).name or "trajectory"


def result_paths(path: Path, entries: list[tuple[str, str]]) -> list[Path]:
    """One zip per (estimate name, metric): FILE.zip alone, else FILE_<estimate>_<metric>.zip."""
    if len(entries) == 1:
        return [path]
    stems = [Path(name).stem for name, _ in entries]
    unique = len(set(zip(stems, (m for _, m in entries)))) == len(entries)
    return [
        path.with_name(f"{path.stem}_{stem if unique else k + 1}_{metric.lower()}{path.suffix or '.zip'}")
        for k, (stem, (_, metric)) in enumerate(zip(stems, entries))
    ]


def write_results(
    path: str | Path,
    reference_name: str,
    rows: list[tuple[str, int, EvaluationResult]],
    options: EvalOptions,
) -> list[Path]:
    """Write the zip(s) atomically; returns their paths."""
    items = [(name, result, m) for name, _, result in rows for m in (result.ape, result.rpe) if m is not None]
    paths = result_paths(Path(path), [(name, m.metric) for name, _, m in items])
    for target, (name, result, metric) in zip(paths, items):
        ref_name, est_name = _member(reference_name), _member(name)
        if est_name == ref_name:
            est_name += "_estimate"
        write_bytes_atomic(target, result_zip(metric, result, options, ref_name, est_name))
    return paths
