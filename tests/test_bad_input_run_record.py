"""Bad input corpus: a run folder's record RUN/run.json, malformed in each way a hand edit or a truncated write
can leave it; `segment RUN` and `slam --run RUN` read it first."""

from __future__ import annotations

import json
import shutil

import pytest
from bad_input_helpers import assert_clean_error, run_cli, sim_dataset, write

FAST = '[extract]\nencoder = "classic"\npreset = "fast"\nevery = 3\n[segment]\npreset = "fast"\n'


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A run folder after `extract` (its run.json names the dataset and the extract settings)."""
    from loss_slam_cli import cli

    root = tmp_path_factory.mktemp("record")
    data = sim_dataset(root)
    fast = write(root / "fast.toml", FAST)
    try:
        cli.main(["--config", str(fast), "extract", str(data), "--run", str(root / "run"), "--no-progress"])
    except SystemExit as exc:
        assert not exc.code
    return root / "run", fast


def _edit(record: dict, change) -> object:
    doc = json.loads(json.dumps(record))
    return change(doc)


def _set(path: str, value):
    def change(doc):
        *parents, last = path.split(".")
        target = doc
        for key in parents:
            target = target[key]
        target[last] = value
        return doc
    return change


def _drop(key: str):
    return lambda doc: {k: v for k, v in doc.items() if k != key}


BROKEN = {
    "a_list": (lambda doc: [], "run.json"),
    "no_dataset": (_drop("dataset"), "dataset"),
    "no_config": (_drop("config"), "config"),
    "stages_a_string": (_set("stages", "abc"), "stages"),
    "unknown_stage": (_set("stages", ["dataset", "extract", "render"]), "stages[2]"),
    "dataset_path_a_number": (_set("dataset.path", 5), "dataset.path"),
    "empty_dataset_path": (_set("dataset.path", ""), "dataset.path"),
    "version_3": (_set("version", 3), "version"),
    "alpha_a_string": (_set("config.slam.alpha", "abc"), "config.slam.alpha"),
    "alpha_out_of_range": (_set("config.slam.alpha", 7.0), "config.slam.alpha"),
    "k_max_negative": (_set("config.segment.k_max", -3), "config.segment.k_max"),
    "every_a_string": (_set("config.extract.every", "3"), "config.extract.every"),
    "intrinsics_3_numbers": (_set("config.dataset.intrinsics", [500.0, 500.0, 320.0]), "config.dataset.intrinsics"),
    "section_a_list": (_set("config.slam", [1, 2]), "config.slam"),
    "unknown_section": (_set("config.render", {}), "config"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
@pytest.mark.parametrize("command", ["segment", "slam"])
def test_a_malformed_run_record_is_one_line_naming_the_key(made, tmp_path, capsys, case, command):
    run, fast = made
    copy = shutil.copytree(run, tmp_path / "run")
    change, named = BROKEN[case]
    record = json.loads((copy / "run.json").read_text())
    (copy / "run.json").write_text(json.dumps(_edit(record, change)))
    args = ["segment", copy] if command == "segment" else ["slam", "--run", copy]
    error = assert_clean_error(run_cli(capsys, "--config", fast, *args, "--no-progress"), "run.json", named)
    assert "--overwrite with the DATASET" in error


@pytest.mark.parametrize("content", [b"", b"{\"schema\": \"loss-slam/run\", \"ver", b"\xff\xfe\x00binary"])
def test_a_truncated_or_binary_run_record(made, tmp_path, capsys, content):
    run, fast = made
    copy = shutil.copytree(run, tmp_path / "run")
    (copy / "run.json").write_bytes(content)
    assert_clean_error(run_cli(capsys, "--config", fast, "segment", copy, "--no-progress"), "run.json")


def test_a_record_of_another_version_keeps_the_keys_it_knows(made, tmp_path, capsys):
    """A key this version does not know (written by another version) is left out, not an error."""
    run, fast = made
    copy = shutil.copytree(run, tmp_path / "run")
    record = json.loads((copy / "run.json").read_text())
    record["config"]["segment"]["a_future_option"] = 1
    (copy / "run.json").write_text(json.dumps(record))
    r = run_cli(capsys, "--config", fast, "segment", copy, "--no-progress")
    assert r.code == 0, r.stderr


def test_overwrite_with_the_dataset_replaces_a_broken_record(made, tmp_path, capsys):
    run, fast = made
    copy = shutil.copytree(run, tmp_path / "run")
    record = json.loads((run / "run.json").read_text())
    (copy / "run.json").write_text('{"schema": "loss-slam/run", "ver')
    r = run_cli(capsys, "--config", fast, "slam", record["dataset"]["path"], "--run", copy, "--overwrite", "--no-progress")
    assert r.code == 0, r.stderr
    assert json.loads((copy / "run.json").read_text())["stages"] == ["dataset", "extract", "segment", "slam"]
    assert json.loads((copy / "report.json").read_text())["complete"] is True
