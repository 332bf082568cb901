"""Bad input corpus: the config file (--config, every section) and the command line itself (usage errors)."""

from __future__ import annotations

import pytest
from bad_input_helpers import assert_clean_error, run_cli, write

# (section, key, bad TOML value, what the error names)
BAD_VALUES = [
    ("sim", "seed", "-1", "seed"),
    ("sim", "frames", '"many"', "frames"),
    ("sim", "width", "0", "width"),
    ("sim", "objects", "-3", "objects"),
    ("sim", "odom_noise", "-0.5", "odom_noise"),
    ("sim", "max_range", "0", "max_range"),
    ("sim", "format", "3", "format"),
    ("slam", "seed", "-7", "seed"),
    ("slam", "alpha", "2.0", "alpha"),
    ("slam", "beta", "1.0", "beta"),
    ("slam", "beta", '"high"', "beta"),
    ("slam", "search_radius", "0", "search_radius"),
    ("slam", "pixel_sigma", "-2", "pixel_sigma"),
    ("slam", "geometric_only", '"yes"', "geometric_only"),
    ("slam", "map_png", "1", "map_png"),
    ("slam", "relinearize_skip", "0", "relinearize_skip"),
    ("slam", "backend", "[1, 2]", "backend"),
    ("segment", "seed", "-1", "seed"),
    ("segment", "k_max", "0", "k_max"),
    ("segment", "saliency_threshold", "1.5", "saliency_threshold"),
    ("segment", "threads", "-1", "threads"),  # 0: the preset's
    ("segment", "grabcut_iterations", "-2", "grabcut_iterations"),  # -1: the preset's
    ("segment", "elbow_ratio", "0", "elbow_ratio"),
    ("segment", "min_area", "-10", "min_area"),
    ("segment", "drop_border", "0", "drop_border"),
    ("extract", "batch_size", "0", "batch_size"),
    ("extract", "every", "-2", "every"),
    ("extract", "stride", "3.5", "stride"),
    ("extract", "saliency_heads", '"0,2"', "saliency_heads"),
    ("extract", "saliency_heads", '["a"]', "saliency_heads"),
    ("dataset", "intrinsics", "[500.0, 500.0, 320.0]", "intrinsics"),
    ("dataset", "intrinsics", '["a", "b", "c", "d"]', "intrinsics"),
    ("dataset", "sync_tolerance", "-0.1", "sync_tolerance"),
    ("dataset", "rgb_topic", "5", "rgb_topic"),
    ("eval", "t_max_diff", "-1", "t_max_diff"),
    ("eval", "delta", "0", "delta"),
    ("eval", "align", '"true"', "align"),
    ("train", "seed", "-1", "seed"),
    ("train", "steps", "0", "steps"),
    ("train", "lr", "0", "lr"),
    ("train", "global_scale", "[0.4]", "global_scale"),
    ("train", "num_heads", "2.5", "num_heads"),
    ("train", "teacher_momentum", "1.5", "teacher_momentum"),
]


@pytest.mark.parametrize("section, key, value, named", BAD_VALUES, ids=[f"{s}.{k}={v}" for s, k, v, _ in BAD_VALUES])
def test_bad_value_in_config_file(tmp_path, capsys, section, key, value, named):
    cfg = write(tmp_path / "bad.toml", f"[{section}]\n{key} = {value}\n")
    line = assert_clean_error(run_cli(capsys, "--config", cfg, "dump-config"), cfg, f"[{section}]", named)
    assert line.count(":") >= 3  # file, key and the problem


@pytest.mark.parametrize("section", ["dataset", "extract", "segment", "slam", "eval", "sim", "train"])
def test_unknown_key_in_each_section(tmp_path, capsys, section):
    cfg = write(tmp_path / "bad.toml", f"[{section}]\nno_such_key = 1\n")
    assert_clean_error(run_cli(capsys, "--config", cfg, "dump-config"), cfg, "no_such_key")


CONFIG_FILES = {
    "missing": (None, "no such config file"),
    "a folder": ("folder", "folder"),
    "not TOML": ("[slam\nalpha = ", "not valid TOML"),
    "binary": (b"\xff\xfe\x00\x01binary", "bad.toml"),
    "unknown section": ("[mapping]\nx = 1\n", "[mapping]"),
    "section not a table": ("slam = 3\n", "[slam]"),
    "duplicate key": ("[slam]\nalpha = 0.5\nalpha = 0.6\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", list(CONFIG_FILES))
def test_config_file_itself(tmp_path, capsys, case):
    content, named = CONFIG_FILES[case]
    path = tmp_path / "bad.toml"
    if content == "folder":
        path.mkdir()
    elif content is not None:
        write(path, content)
    assert_clean_error(run_cli(capsys, "--config", path, "dump-config"), path, named)


@pytest.mark.parametrize("command", ["info", "sim", "extract", "segment", "slam", "eval", "train-encoder", "dump-config"])
def test_a_bad_config_stops_every_command(tmp_path, capsys, command):
    cfg = write(tmp_path / "bad.toml", "[sim]\nseed = -1\n")
    assert_clean_error(run_cli(capsys, "--config", cfg, command, tmp_path / "x"), "seed")


@pytest.mark.parametrize("command", ["info", "sim", "extract", "segment", "slam", "eval", "train-encoder", "dump-config"])
def test_unknown_option(capsys, command):
    r = run_cli(capsys, command, "--no-such-flag")
    assert r.code == 2
    assert_clean_error(r, "--no-such-flag", f"loss-slam {command} --help")


@pytest.mark.parametrize("command, named", [("info", "path"), ("sim", "out"), ("extract", "DATASET"),
                                            ("segment", "RUN"), ("slam", "DATASET"), ("train-encoder", "data")])
def test_missing_argument(capsys, command, named):
    r = run_cli(capsys, command)
    assert r.code == 2
    assert_clean_error(r, "Missing", named)


@pytest.mark.parametrize("args, named", [
    (["sim", "x", "--seed", "abc"], "--seed"),
    (["sim", "x", "--frames", "1.5"], "--frames"),
    (["slam", "x", "--alpha", "high"], "--alpha"),
    (["eval", "a", "b", "--delta", "x"], "--delta"),
    (["no-such-command"], "no-such-command"),
])
def test_value_of_the_wrong_type(capsys, args, named):
    r = run_cli(capsys, *args)
    assert r.code == 2
    assert_clean_error(r, named)
