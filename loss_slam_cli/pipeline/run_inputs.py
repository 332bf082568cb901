"""A run remembers its inputs: RUN/run.json holds the dataset and the resolved config of the stages so far.

The first stage that writes a run records them; a later stage given only the run folder takes them, so
`extract DATASET --run RUN --rgb-topic /cam --intrinsics ...`, then `segment RUN`, then `slam --run RUN`
repeat no option. Precedence: defaults < the run's record < the --config file < command-line flags. A setting
given now (file or flag) that contradicts the record of the dataset or of a finished extract (whose features
the run caches and cannot mix) is a one-line error naming the flag and the config key, or, with --overwrite,
a fresh run: the cached outputs are removed and the new settings recorded over the old ones. [segment] and [slam] settings are
remembered too but may change (segment's cache is keyed by its parameters, the back end reruns every time);
the closed-set options and the pace of a real-time replay are not carried over (they are this command's). The ground-truth options
(`--groundtruth-topic`, `--groundtruth-frame(s)`) are carried but never conflict: one given now replaces
the recorded ones.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from loss_slam_cli import __version__
from loss_slam_cli.atomic import write_text_atomic
from loss_slam_cli.config import Config, override, to_toml
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.formats.run_record import SCHEMA, VERSION
from loss_slam_cli.pipeline.layout import RunLayout

CACHED_SECTIONS = ("dataset", "extract")  # their record, once made, binds the run
RECORDED_SECTIONS = CACHED_SECTIONS + ("segment", "slam")
NOT_CARRIED = {"segment": {"external_detections", "num_classes", "min_score", "max_time_diff", "save_masks"},
               "slam": {"realtime", "realtime_rate", "realtime_queue"}}  # a replay's pace is this command's choice
# runtime choices that do not change a result, and so never contradict a record; the ground truth is no
# input of any cached stage (it only scores the run), so another one is taken and recorded
GROUNDTRUTH_KEYS = {"groundtruth_topic", "groundtruth_frames", "groundtruth_frame"}
NOT_COMPARED = {"extract": {"device", "batch_size", "download", "weights"}, "segment": {"save_masks"},
                "dataset": GROUNDTRUTH_KEYS}


@dataclass
class RunInputs:
    dataset_path: Path
    dataset_format: str  # the reader that opened it (tum, rosbag1, ...), never "auto" once resolved
    config: Config
    stages: set[str]  # sections whose outputs the run holds: "dataset" always, "extract", "segment" once run


def explicit_settings(file_config: Config, flags: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """What the user set now: the --config file's values that differ from the defaults, then the flags given."""
    defaults = Config()
    given: dict[str, dict[str, Any]] = {}
    for section in RECORDED_SECTIONS:
        file_values = dataclasses.asdict(getattr(file_config, section))
        default_values = dataclasses.asdict(getattr(defaults, section))
        given[section] = {k: v for k, v in file_values.items() if v != default_values[k]}
        given[section].update({k: v for k, v in flags.get(section, {}).items() if v is not None})
    return given


def _dataset_of_feature_store(layout: RunLayout) -> Path | None:
    """Run folders made before run.json existed: the feature store's manifest names the dataset."""
    from loss_slam_cli.feature_store import FeatureStore

    store = FeatureStore(layout.root)
    if not store.exists():
        return None
    recorded = store.read_manifest().get("dataset") or {}
    return Path(recorded["path"]) if isinstance(recorded, dict) and recorded.get("path") else None


def read_run_inputs(layout: RunLayout) -> RunInputs | None:
    from loss_slam_cli.formats.config_sections import SectionError, check_section
    from loss_slam_cli.formats.run_record import RunRecord
    from loss_slam_cli.formats.validation import parse
    from loss_slam_cli.segment.presets import unset_paper_values

    path = layout.inputs
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot read the run record ({exc}); pass --overwrite with the DATASET for a fresh run") from None
    if not isinstance(doc, dict):
        raise InputError(path, f"not a loss-slam run record (a JSON {type(doc).__name__}, not an object); "
                               "pass --overwrite with the DATASET for a fresh run")
    if doc.get("schema") != SCHEMA:
        raise InputError(path, f"not a loss-slam run record (schema {doc.get('schema')!r}, expected {SCHEMA!r})")
    try:
        record = parse(RunRecord, doc, path)
    except InputError as exc:
        raise InputError(path, f"{exc.problem}; pass --overwrite with the DATASET for a fresh run") from None
    cfg = Config()
    for section in RECORDED_SECTIONS:
        values = record.config.get(section, {})
        if section == "segment" and record.version == 1:
            values = unset_paper_values(values)
        known = {f.name for f in dataclasses.fields(getattr(cfg, section))}
        try:
            setattr(cfg, section, check_section(section, dataclasses.replace(
                getattr(cfg, section), **{k: v for k, v in values.items() if k in known})))
        except SectionError as exc:
            raise InputError(path, f"config.{section}.{exc}; pass --overwrite with the DATASET for a fresh run") from None
    return RunInputs(Path(record.dataset.path), record.dataset.format, cfg, {"dataset", *record.stages})


def settle_inputs(
    layout: RunLayout,
    dataset_path: Path | None,
    file_config: Config,
    flags: dict[str, dict[str, Any]],
    overwrite: bool = False,
) -> tuple[Path, Config]:
    """The dataset and config this stage runs with (see the module docstring)."""
    given = explicit_settings(file_config, flags)
    stored = _stored_unless_overwritten(layout, dataset_path, overwrite)
    if stored is None:
        dataset_path = dataset_path or _dataset_of_feature_store(layout)
        if dataset_path is None:
            raise UsageError(
                f"{layout.root}: no run here (no run.json, no features/): give the DATASET, "
                "or make the run first with `loss-slam extract DATASET --run RUN`"
            )
        return dataset_path, _apply(file_config, given)
    conflicts = _conflicts(stored, dataset_path, given)
    if conflicts and not overwrite:
        raise UsageError(
            f"{layout.inputs}: {conflicts[0]}"
            + (f" (and {len(conflicts) - 1} more)" if len(conflicts) > 1 else "")
            + "; pass --overwrite for a fresh run, or another --run"
        )
    if conflicts:
        clear_front_end(layout)  # a fresh run, still with the recorded settings that nothing contradicts
    kept = [s for s in RECORDED_SECTIONS if s in stored.stages or s == "slam"]
    base = dataclasses.replace(file_config, **{s: _carried(stored.config, file_config, s) for s in kept})
    if given["dataset"].get("format", "auto") == "auto" and base.dataset.format == "auto":
        base.dataset = dataclasses.replace(base.dataset, format=stored.dataset_format)
    if GROUNDTRUTH_KEYS & set(given["dataset"]):  # a ground truth named now replaces the recorded one
        base.dataset = dataclasses.replace(base.dataset, **{k: "" for k in GROUNDTRUTH_KEYS})
    return dataset_path or stored.dataset_path, _apply(base, given)


def _stored_unless_overwritten(layout: RunLayout, dataset_path: Path | None, overwrite: bool) -> RunInputs | None:
    """The run's record; an unreadable one is an error, unless --overwrite with a DATASET starts afresh."""
    try:
        return read_run_inputs(layout) if layout.root.is_dir() else None
    except InputError:
        if not (overwrite and dataset_path):
            raise
        clear_front_end(layout)
        return None


def _carried(stored: Config, now: Config, section: str):
    keys = NOT_CARRIED.get(section, set())
    return dataclasses.replace(getattr(stored, section), **{k: getattr(getattr(now, section), k) for k in keys})


def _apply(cfg: Config, given: dict[str, dict[str, Any]]) -> Config:
    """The given settings over `cfg`, each checked (type and range) as a flag is."""
    return dataclasses.replace(cfg, **{s: override(getattr(cfg, s), **given[s]) for s in RECORDED_SECTIONS})


def _conflicts(stored: RunInputs, dataset_path: Path | None, given: dict[str, dict[str, Any]]) -> list[str]:
    out = []  # another dataset path is checked once it is open (a moved copy of the recording is the same one)
    for section in sorted(stored.stages & set(CACHED_SECTIONS), key=CACHED_SECTIONS.index):
        recorded = dataclasses.asdict(getattr(stored.config, section))
        for key, value in given[section].items():
            if key in NOT_COMPARED.get(section, ()):
                continue
            if section == "dataset" and key == "format" and value in ("auto", stored.dataset_format):
                continue
            if _normal(recorded.get(key)) != _normal(value):
                flag = "--" + key.replace("_", "-")
                out.append(f"{flag} ([{section}] {key}) is {recorded.get(key)!r} in this run, {value!r} now")
    return out


def _normal(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_normal(v) for v in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return value
    return float(value)


def record_inputs(layout: RunLayout, dataset_path: Path, dataset_format: str, cfg: Config, stages: Iterable[str]) -> None:
    """Write RUN/run.json and RUN/config.toml (atomically), with `stages` ("extract", "segment", "slam") as run."""
    previous = read_run_inputs(layout)
    stages = sorted((previous.stages if previous else set()) | {"dataset", *stages})
    config = {s: dataclasses.asdict(getattr(cfg, s)) for s in RECORDED_SECTIONS}
    config["dataset"]["format"] = dataset_format
    doc = {
        "schema": SCHEMA,
        "version": VERSION,
        "loss_slam_version": __version__,
        "dataset": {"path": str(Path(dataset_path).resolve()), "format": dataset_format},
        "stages": stages,
        "config": config,
    }
    write_text_atomic(layout.inputs, json.dumps(doc, indent=1) + "\n")
    write_text_atomic(layout.config, to_toml(cfg))


def clear_front_end(layout: RunLayout) -> None:
    """--overwrite: remove what the run cached (only the files the layout names) and its record."""
    for path in layout.front_end_outputs() + layout.slam_outputs() + [layout.inputs, layout.config]:
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
