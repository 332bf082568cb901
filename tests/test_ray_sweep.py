"""`experiment noise-sweep --ray`: the same files as a serial run, byte for byte; resumable; failing units
retried once then named, the others kept (a real local Ray instance with 2 CPUs)."""

import json
import sys

import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.pipeline.distributed.units import run_on_ray, run_serial
from loss_slam_cli.progress import StageProgress
from loss_slam_cli.sim.generate import generate
from ray_helpers import ray_cluster  # noqa: F401 - the shared Ray instance
from test_slam_cli import main  # noqa: F401 - the CLI in-process

SWEEP = ("--detections", "oracle", "--multipliers", "1..2", "--seeds", "1", "--variants", "odometry,ml,em", "--no-progress")


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "world"
    generate(out, SimConfig(seed=3, frames=24, width=160, height=120, objects=8))
    return out


@pytest.fixture(scope="module")
def serial(world, tmp_path_factory):
    from loss_slam_cli import cli as entry

    out = tmp_path_factory.mktemp("serial")
    with pytest.raises(SystemExit) as done:
        entry.main(["experiment", "noise-sweep", str(world), *SWEEP, "--out", str(out)])
    assert not done.value.code
    return out


def timings(out):
    return json.loads((out / "noise_sweep_timings.json").read_text())


def test_sweep_on_ray_is_byte_identical_to_serial_and_resumes(world, serial, tmp_path, main, ray_cluster):
    out = tmp_path / "ray"
    r = main("experiment", "noise-sweep", world, *SWEEP, "--out", out, "--ray", "local")
    assert r.returncode == 0, r.stderr
    for name in ("noise_sweep.json", "noise_sweep.md"):
        assert (out / name).read_bytes() == (serial / name).read_bytes(), name
    assert timings(out)["computed"] == 6 and timings(out)["runner"].startswith("ray")
    assert len(json.loads((out / "noise_sweep.json").read_text())["cells"]) == 6

    # A killed run: one cell never written, one half-written; the rerun computes those two only.
    (out / "cells" / "M1_s0_em.json").unlink()
    (out / "cells" / "M2_s0_ml.json").write_text('{"schema": "loss-slam/sweep-cell", "ke')
    r = main("experiment", "noise-sweep", world, *SWEEP, "--out", out, "--ray")  # the flag alone: local
    assert r.returncode == 0, r.stderr
    assert (timings(out)["computed"], timings(out)["reused"]) == (2, 4)
    assert (out / "noise_sweep.json").read_bytes() == (serial / "noise_sweep.json").read_bytes()

    # Other settings do not reuse the cells.
    r = main("experiment", "noise-sweep", world, *SWEEP, "--out", out, "--geometric-backend", "ml")
    assert r.returncode == 0 and timings(out)["computed"] == 6


def flaky_units(tmp_path):
    """A unit function for the runners: 'flaky' fails on its first try only, 'broken' on every try."""
    marks = tmp_path / "marks"
    marks.mkdir()

    def work(shared, unit):
        tries = marks / unit
        tries.write_text(tries.read_text() + "x" if tries.exists() else "x")
        if unit == "broken" or (unit == "flaky" and tries.read_text() == "x"):
            raise ValueError(f"{unit} try {len(tries.read_text())}")
        return shared + len(unit)

    return work, marks


@pytest.mark.parametrize("on_ray", [False, True])
def test_a_unit_that_raises_is_retried_once_then_named_and_the_others_are_kept(tmp_path, on_ray, request):
    work, marks = flaky_units(tmp_path)
    kept = {}
    units = ["fine", "flaky", "broken", "also fine"]
    with StageProgress("units", total=len(units), enabled=False) as bar:
        if on_ray:
            ray = request.getfixturevalue("ray_cluster")
            failures = run_on_ray(ray, work, 100, units, str, kept.__setitem__, bar)
        else:
            failures = run_serial(work, 100, units, str, kept.__setitem__, bar)
    assert kept == {"fine": 104, "flaky": 105, "also fine": 109}
    assert [f.name for f in failures] == ["broken"]
    assert failures[0].line() == "broken: failed 2 times: ValueError: broken try 2"
    assert {p.name: p.read_text() for p in marks.iterdir()} == {"fine": "x", "flaky": "xx", "broken": "xx", "also fine": "x"}
    assert bar.done == 4


def test_ray_flag_without_ray_is_a_one_line_error(world, tmp_path, main, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where Ray is not installed
    r = main("experiment", "noise-sweep", world, *SWEEP, "--out", tmp_path / "x", "--ray", "local")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "pip install 'loss-slam[ray]'" in r.stderr
