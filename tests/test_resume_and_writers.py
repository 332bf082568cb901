"""Per resumable stage: a second writer is refused, and a SIGKILLed run resumes to byte-identical outputs.

Each stage's real command runs in a subprocess (A). When its first outputs appear, A is stopped (SIGSTOP) and
the same command in this process (B) must fail in one line naming A's pid, without changing a byte of the run
folder (A's temp files included). Then A is SIGKILLed, the command is run again (it resumes), and its outputs
must be byte-identical to an uninterrupted run's. The killed and the clean run use the same relative paths (in
two working folders), so the paths written inside the outputs agree as well; only wall and CPU times (report
.json's speed fields, a sweep cell's seconds, the training manifest's times and machine) are left out of the comparison.

Stages: extract (frame files), segment (its per-frame cache), slam (its front end resumes, the back end runs
again), experiment noise-sweep (cells), batch (recordings), train-encoder (the checkpoint).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from bad_input_helpers import Outcome, assert_clean_error, sim_dataset, write

FAST = ('[extract]\nencoder = "classic"\npreset = "fast"\nevery = 2\nbatch_size = 1\n'
        '[segment]\npreset = "fast"\n[train]\ncheckpoint_every = 1\nimage_side = 24\n')
TINY_TRAIN = ["--steps", "12", "--threads", "1", "--batch-size", "2", "--embed-dim", "16", "--depth", "1", "--heads", "2",
              "--patch", "8", "--global-size", "16", "--local-size", "8", "--local-crops", "1", "--out-dim", "16", "--quiet"]
TIMING_KEYS = ("keyframes_per_second", "keyframes_per_cpu_second", "per_keyframe_ms", "per_keyframe_cpu_ms",
               "stage_seconds", "peak_rss_mb")
KEYFRAMES = 6  # 12 frames, every 2nd


@dataclass(frozen=True)
class Inputs:
    data: Path  # a sim world (12 frames, 160x120)
    worlds: tuple[Path, ...]  # three worlds for batch
    images: Path  # training images
    config: Path  # FAST
    extracted: Path  # a working folder holding run/ with the world's features


@dataclass(frozen=True)
class Stage:
    args: Callable[[Inputs], list[str]]
    units: Callable[[Path], int]  # how many of the stage's units (frames, cells, recordings...) are written
    total: int
    finished: Callable[[Path], bool]
    outputs: Callable[[Path], dict[str, bytes]]
    prepare: Callable[[Path, Inputs], None] = lambda work, inputs: None
    at_least: int = 2  # units written before A is stopped


def _files(root: Path, pattern: str = "*") -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob(pattern)) if p.is_file()}


def _count(pattern: str) -> Callable[[Path], int]:
    return lambda work: len(list(work.glob(pattern)))


def _report_without_times(path: Path) -> bytes:
    report = json.loads(path.read_text())
    return json.dumps({k: v for k, v in report.items() if k not in TIMING_KEYS}, sort_keys=True).encode()


def _slam_outputs(run: Path) -> dict[str, bytes]:
    out = {name: (run / name).read_bytes() for name in ("trajectory.tum", "odometry.tum", "landmarks.json", "map.png")}
    out["report.json without times"] = _report_without_times(run / "report.json")
    return out


def _model_without_times(work: Path) -> dict[str, bytes]:
    manifest = json.loads((work / "out" / "vit.json").read_text())
    for key in ("wall_seconds_this_run", "seconds_per_step", "date", "machine", "resumed_from_step"):
        manifest["training"].pop(key)
    return {"vit.pth": (work / "out" / "vit.pth").read_bytes(), "manifest": json.dumps(manifest, sort_keys=True).encode()}


def _cells_without_times(sweep: Path) -> dict[str, bytes]:
    out = {}
    for path in sorted((sweep / "cells").glob("*.json")):
        cell = json.loads(path.read_text())
        for key in ("seconds", "keyframes_per_second"):
            cell["cell"].pop(key)
        out[path.name] = json.dumps(cell, sort_keys=True).encode()
    return out


def _copy_features(work: Path, inputs: Inputs) -> None:
    shutil.copytree(inputs.extracted / "run", work / "run")


def _recordings_done(work: Path) -> int:
    return len(list(work.glob("runs/*/batch_done.json")))


STAGES = {
    "extract": Stage(
        args=lambda i: ["--config", i.config, "extract", i.data, "--run", "run", "--no-progress"],
        units=_count("run/features/frame_*.npz"), total=KEYFRAMES,
        finished=lambda w: json.loads((w / "run/features/manifest.json").read_text())["complete"],
        outputs=lambda w: _files(w / "run/features"),
    ),
    "segment": Stage(
        args=lambda i: ["--config", i.config, "segment", "--run", "run", "--no-progress"],
        units=_count("run/segments/open-set/frame_*.json"), total=KEYFRAMES,
        finished=lambda w: (w / "run/detections.jsonl").is_file(),
        outputs=lambda w: {**_files(w / "run/features"), "detections.jsonl": (w / "run/detections.jsonl").read_bytes()},
        prepare=_copy_features,
    ),
    "slam": Stage(
        args=lambda i: ["--config", i.config, "slam", i.data, "--run", "run", "--no-progress"],
        units=_count("run/segments/open-set/frame_*.json"), total=KEYFRAMES,
        finished=lambda w: (w / "run/report.json").is_file(),
        outputs=lambda w: {**_files(w / "run/features"), "detections.jsonl": (w / "run/detections.jsonl").read_bytes(),
                           **_slam_outputs(w / "run")},
    ),
    "noise-sweep": Stage(
        args=lambda i: ["experiment", "noise-sweep", i.data, "--detections", "oracle", "--multipliers", "1,2",
                        "--seeds", "3", "--variants", "odometry,ml,em", "--out", "sweep", "--no-progress"],
        units=_count("sweep/cells/*.json"), total=18, at_least=1,
        finished=lambda w: (w / "sweep/noise_sweep.json").is_file(),
        outputs=lambda w: {**_files(w / "sweep", "noise_sweep.[jm]*"), **_cells_without_times(w / "sweep")},
    ),
    "batch": Stage(
        args=lambda i: ["batch", *i.worlds, "--runs", "runs", "--detections", "oracle", "--no-progress"],
        units=_recordings_done, total=3, at_least=1,
        finished=lambda w: _recordings_done(w) == 3,
        outputs=lambda w: {f"{run.name}/{k}": v for run in sorted((w / "runs").iterdir()) if run.is_dir()
                           for k, v in {**_slam_outputs(run), **_files(run, "batch_done.json")}.items()},
    ),
    "train-encoder": Stage(
        args=lambda i: ["--config", i.config, "train-encoder", i.images, "--out", "out/vit.pth", *TINY_TRAIN],
        units=lambda w: (w / "out/vit.pth.ckpt").is_file() + (w / "out/vit.pth").is_file(), total=2, at_least=1,
        finished=lambda w: (w / "out/vit.pth").is_file(),
        outputs=_model_without_times,
    ),
}


def in_process(cwd: Path, args: list) -> Outcome:
    """The CLI in this process (a subprocess would spend seconds importing torch), run from `cwd`."""
    from loss_slam_cli import cli

    out, err = io.StringIO(), io.StringIO()
    threads = torch.get_num_threads()  # train-encoder --threads sets this process's
    with contextlib.chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            cli.main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    torch.set_num_threads(threads)
    return Outcome(code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Inputs:
    root = tmp_path_factory.mktemp("resume_inputs")
    data = sim_dataset(root)
    worlds = tuple(shutil.copytree(data, root / name) for name in ("wa", "wb", "wc"))
    images = root / "images"
    images.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        cv2.imwrite(str(images / f"{k}.png"), rng.integers(0, 255, (40, 48, 3), dtype=np.uint8))
    config = write(root / "fast.toml", FAST)
    extracted = root / "extracted"
    extracted.mkdir()
    made = in_process(extracted, STAGES["extract"].args(Inputs(data, worlds, images, config, extracted)))
    assert made.code == 0, made.stderr
    return Inputs(data, worlds, images, config, extracted)


@dataclass
class Scenario:
    stage: Stage
    holder: int  # A's pid
    second: Outcome  # B, while A held the run
    untouched: bool  # the run folder byte for byte the same after B
    written: int  # units A had written when killed
    finished_when_killed: bool
    resumed: Outcome
    work: Path
    clean: Path


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _stop_when_written(proc: subprocess.Popen, stage: Stage, work: Path, log: Path, limit_s: float = 300) -> None:
    deadline = time.monotonic() + limit_s
    while stage.units(work) < stage.at_least:
        assert proc.poll() is None, f"the run ended before it could be interrupted: {log.read_text()[-500:]}"
        assert time.monotonic() < deadline, "no output appeared"
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGSTOP)


def run_scenario(stage: Stage, inputs: Inputs, root: Path) -> Scenario:
    work, clean = root / "killed", root / "clean"
    for folder in (work, clean):
        folder.mkdir()
        stage.prepare(folder, inputs)
    args = [str(a) for a in stage.args(inputs)]
    log = root / "a.stderr"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "loss_slam_cli", *args], cwd=work, env=env,
                                stdout=subprocess.DEVNULL, stderr=err)
    try:
        _stop_when_written(proc, stage, work, log)
        before = _snapshot(work)
        second = in_process(work, args)
        untouched = _snapshot(work) == before
    finally:
        proc.kill()  # SIGKILL, stopped or not
        proc.wait()
    written, finished = stage.units(work), stage.finished(work)
    resumed = in_process(work, args)
    reference = in_process(clean, args)
    assert reference.code == 0, reference.stderr
    return Scenario(stage, proc.pid, second, untouched, written, finished, resumed, work, clean)


@pytest.fixture(scope="module", params=list(STAGES))
def scenario(request, inputs, tmp_path_factory) -> Scenario:
    return run_scenario(STAGES[request.param], inputs, tmp_path_factory.mktemp(request.param))


def test_a_second_writer_is_refused_naming_the_holder(scenario):
    line = assert_clean_error(scenario.second, f"pid {scenario.holder}", "in use by another loss-slam run")
    assert scenario.second.code == 1, line
    assert scenario.untouched, "the refused second writer changed the run folder"


def test_resume_after_sigkill_gives_identical_outputs(scenario):
    stage = scenario.stage
    assert stage.at_least <= scenario.written < stage.total and not scenario.finished_when_killed
    assert scenario.resumed.code == 0, scenario.resumed.stderr
    assert stage.finished(scenario.work)
    killed, clean = stage.outputs(scenario.work), stage.outputs(scenario.clean)
    assert killed.keys() == clean.keys()
    assert [k for k in killed if killed[k] != clean[k]] == []
