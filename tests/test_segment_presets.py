"""Segment presets fill only the fields left unset: an explicit option wins, a value equal to the paper's included,
and run folders recorded before (run.json v1, where a preset replaced the paper's values) resume as they ran."""

from __future__ import annotations

import json

import pytest
from segment_helpers import features_for, paint_frame

from loss_slam_cli import cli as entry
from loss_slam_cli.config import SegmentConfig, SimConfig
from loss_slam_cli.pipeline.layout import RunLayout
from loss_slam_cli.pipeline.run_inputs import read_run_inputs
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.presets import PRESET_FIELDS, PRESETS, apply_preset
from loss_slam_cli.sim.generate import generate

RESOLVED = {  # what each preset runs with when nothing is set
    "authors": {"nredo": 10, "threads": 1, "grabcut_iterations": 5, "grabcut_roi_margin": 0},
    "paper": {"nredo": 10, "threads": 2, "grabcut_iterations": 3, "grabcut_roi_margin": 24},
    "fast": {"nredo": 4, "threads": 2, "grabcut_iterations": 3, "grabcut_roi_margin": 24},
}


def _fields(cfg: SegmentConfig) -> dict[str, int]:
    return {k: getattr(cfg, k) for k in PRESET_FIELDS}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_each_preset_fills_every_unset_field(preset):
    cfg = apply_preset(SegmentConfig(preset=preset))
    assert _fields(cfg) == RESOLVED[preset]
    assert apply_preset(cfg) == cfg  # a resolved configuration comes back as it is


@pytest.mark.parametrize("preset, field, value", [
    ("fast", "nredo", 10), ("paper", "threads", 1), ("paper", "grabcut_roi_margin", 0),
    ("paper", "grabcut_iterations", 5), ("authors", "threads", 2), ("fast", "grabcut_iterations", 0),
])
def test_an_explicit_value_wins_even_the_papers(preset, field, value):
    cfg = apply_preset(SegmentConfig(preset=preset, **{field: value}))
    assert getattr(cfg, field) == value
    assert {k: v for k, v in _fields(cfg).items() if k != field} == {
        k: v for k, v in RESOLVED[preset].items() if k != field}


def test_fast_with_the_papers_restarts_clusters_as_paper_does():
    # fast and paper share every k-means field but nredo: given nredo 10, fast's k-means is paper's, fit for fit
    frame = paint_frame(seed=9)
    features = features_for(frame)
    _, paper = segment_frame(frame.rgb, frame.depth, frame.K, features, SegmentConfig(preset="paper"))
    _, fast10 = segment_frame(frame.rgb, frame.depth, frame.K, features, SegmentConfig(preset="fast", nredo=10))
    assert fast10.clustering.ssd == paper.clustering.ssd and paper.clustering.k >= 2
    assert (fast10.clustering.labels == paper.clustering.labels).all()


def _run_cli(capsys, *args) -> tuple[int, str]:
    try:
        entry.main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("world") / "room"
    generate(out, SimConfig(seed=37, frames=4, width=160, height=120, objects=6))
    return out


def test_flags_equal_to_the_papers_are_recorded_and_resumed(world, tmp_path, capsys):
    run = tmp_path / "run"
    assert _run_cli(capsys, "extract", world, "--run", run, "--encoder", "classic", "--no-progress")[0] == 0
    code, out = _run_cli(capsys, "segment", run, "--preset", "fast", "--nredo", "10", "--threads", "1", "--no-progress")
    assert code == 0 and "4 computed" in out
    recorded = json.loads((run / "run.json").read_text())["config"]["segment"]
    assert (recorded["preset"], recorded["nredo"], recorded["threads"]) == ("fast", 10, 1)
    assert recorded["grabcut_iterations"] == PRESET_FIELDS["grabcut_iterations"]  # left to the preset
    code, out = _run_cli(capsys, "segment", run, "--no-progress")  # the record: the same parameters, the cache
    assert code == 0 and "0 computed, 4 from the cache" in out
    code, out = _run_cli(capsys, "segment", run, "--nredo", "0", "--no-progress")  # unset: fast's 4 restarts
    assert code == 0 and "4 computed" in out


def test_a_version_1_record_reads_its_paper_values_as_unset(world, tmp_path, capsys):
    run = tmp_path / "run"
    assert _run_cli(capsys, "extract", world, "--run", run, "--encoder", "classic", "--no-progress")[0] == 0
    doc = json.loads((run / "run.json").read_text())
    doc["version"] = 1  # as the code before PRESET_FIELDS wrote it: the paper's values, which the preset replaced
    doc["config"]["segment"].update(preset="fast", nredo=10, threads=1, grabcut_iterations=5, grabcut_roi_margin=12)
    (run / "run.json").write_text(json.dumps(doc))
    cfg = read_run_inputs(RunLayout(run)).config.segment
    assert _fields(cfg) == {**dict(PRESET_FIELDS), "grabcut_roi_margin": 12}  # 12 was set, the others were not
    assert _fields(apply_preset(cfg)) == {**RESOLVED["fast"], "grabcut_roi_margin": 12}
