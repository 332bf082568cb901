"""`loss-slam eval` end to end: tables, JSON (= evo's numbers), plots, config, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from eval_helpers import assert_close, assert_stats_equal, evo_result, ground_truth, perturbed, write_pair, Scenario
from loss_slam_cli.cli import main
from loss_slam_cli.trajectory import Trajectory, write_tum

GOOD_LINE = "1.0 0 0 0 0 0 0 1"


def run_eval(capsys, *args):
    with pytest.raises(SystemExit) as exit_info:
        main(["eval", *map(str, args)])
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    gt = ground_truth(200, seed=11)
    est = perturbed(gt, seed=12, scale=0.6)
    est = Trajectory(est.timestamps + 0.003, est.positions, est.quaternions)
    return write_pair(tmp_path_factory.mktemp("cli"), Scenario("scaled", gt, est))


def test_json_numbers_equal_evo(pair, tmp_path, capsys):
    gt, est = pair
    out_json = tmp_path / "deep" / "eval.json"
    code, out, err = run_eval(
        capsys, est, gt, "-as", "--rpe", "--delta", "0.3", "--delta-unit", "m", "--json", out_json
    )
    assert code == 0, err
    report = json.loads(out_json.read_text())
    [entry] = report["results"]
    evo_ape = evo_result(gt, est, align=True, correct_scale=True)
    evo_rpe = evo_result(gt, est, align=True, correct_scale=True, rpe={"delta": 0.3, "delta_unit": "m"})
    assert_stats_equal(entry["ape"]["statistics"], evo_ape.stats, "APE")
    assert_stats_equal(entry["rpe"]["statistics"], evo_rpe.stats, "RPE")
    assert entry["matched_poses"] == len(evo_ape.np_arrays["timestamps"]) == 200
    assert entry["rpe"]["count"] == len(evo_rpe.np_arrays["error_array"])
    evo_sim3 = evo_ape.np_arrays["alignment_transformation_sim3"]
    assert np.allclose(entry["alignment"]["transform"], evo_sim3, rtol=1e-9, atol=1e-12)
    assert_close(entry["alignment"]["scale"], float(np.cbrt(np.linalg.det(evo_sim3[:3, :3]))), "scale")
    assert entry["alignment"]["method"] == "sim3" and report["options"]["delta_unit"] == "m"
    assert f"{evo_ape.stats['rmse']:.6f}" in out  # the table shows the same number
    assert not [p for p in out_json.parent.iterdir() if p.name != "eval.json"]  # atomic: no temp files left


def test_several_estimates_give_one_comparison_table(tmp_path, capsys):
    gt = ground_truth(150, seed=13)
    write_tum(tmp_path / "gt.txt", gt)
    names = []
    for k, noise in enumerate((0.01, 0.03, 0.09)):
        names.append(tmp_path / f"backend{k}.tum")
        write_tum(names[-1], perturbed(gt, seed=20 + k, position_noise=noise))
    code, out, err = run_eval(capsys, *names, tmp_path / "gt.txt", "-a", "--json", tmp_path / "all.json")
    assert code == 0, err
    assert out.count("APE w.r.t. translation part") == 1
    rmse = [r["ape"]["statistics"]["rmse"] for r in json.loads((tmp_path / "all.json").read_text())["results"]]
    assert rmse == sorted(rmse)  # more noise, more error
    row = next(line for line in out.splitlines() if "rmse" in line)
    assert [f"{v:.6f}" for v in rmse] == [cell for cell in row.replace("│", " ").split() if cell != "rmse"]


def test_plot_is_a_png_with_content(pair, tmp_path, capsys):
    gt, est = pair
    png = tmp_path / "eval.png"
    code, _, err = run_eval(capsys, est, gt, "-as", "--rpe", "--plot", png)
    assert code == 0, err
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image

    image = matplotlib.image.imread(png)
    assert image.shape[0] > 300 and image.shape[1] > 1000
    assert image[..., :3].std() > 0.05  # not blank
    code, _, _ = run_eval(capsys, est, gt, "-as", "--rpe", "--plot", tmp_path / "again.png")
    assert (tmp_path / "again.png").read_bytes() == data  # deterministic


def test_plot_format_follows_the_suffix_and_an_unknown_one_is_refused(pair, tmp_path, capsys):
    gt, est = pair
    for name, magic in (("eval.svg", b"<?xml"), ("eval.PDF", b"%PDF")):
        code, _, err = run_eval(capsys, est, gt, "--plot", tmp_path / name)
        assert code == 0, err
        assert (tmp_path / name).read_bytes().startswith(magic)
    code, _, err = run_eval(capsys, est, gt, "--plot", tmp_path / "eval.txt")
    assert code == 2 and "eval.txt" in err and ".png" in err and "Traceback" not in err
    assert not (tmp_path / "eval.txt").exists()


def test_config_section_and_flags(pair, tmp_path, capsys):
    gt, est = pair
    cfg = tmp_path / "eval.toml"
    cfg.write_text("[eval]\nalign = true\ncorrect_scale = true\npose_relation = 'rot'\n")
    with pytest.raises(SystemExit):
        main(["--config", str(cfg), "eval", str(est), str(gt), "--json", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit):
        main(
            [
                "--config",
                str(cfg),
                "eval",
                str(est),
                str(gt),
                "--no-correct-scale",
                "-r",
                "trans",
                "--json",
                str(tmp_path / "b.json"),
            ]
        )
    capsys.readouterr()
    a = json.loads((tmp_path / "a.json").read_text())
    b = json.loads((tmp_path / "b.json").read_text())
    assert a["results"][0]["alignment"]["method"] == "sim3" and a["results"][0]["ape"]["unit"] == "deg"
    assert b["results"][0]["alignment"]["method"] == "se3" and b["results"][0]["ape"]["unit"] == "m"
    assert_stats_equal(
        a["results"][0]["ape"]["statistics"],
        evo_result(gt, est, relation="rotation_angle_deg", align=True, correct_scale=True).stats,
    )


MALFORMED = {
    "7 columns": ("1.0 0 0 0 0 0 1\n", "expected 8"),
    "comma-separated": ("1.0,0,0,0,0,0,0,1\n", "comma"),
    "non-numeric": ("1.0 0 0 zero 0 0 0 1\n", "non-numeric"),
    "zero quaternion": ("1.0 0 0 0 0 0 0 0\n", "zero quaternion"),
}


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_estimate_is_a_one_line_error(pair, tmp_path, capsys, case):
    gt, _ = pair
    text, expected = MALFORMED[case]
    bad = tmp_path / "bad.txt"
    bad.write_text(f"# a comment\n{text}")
    code, _, err = run_eval(capsys, bad, gt)
    assert code != 0
    assert len(err.strip().splitlines()) == 1 and str(bad) in err and expected in err and "Traceback" not in err


def test_malformed_ground_truth_names_the_ground_truth(pair, tmp_path, capsys):
    _, est = pair
    bad = tmp_path / "gt.txt"
    bad.write_text("1.0 0 0 0 0 0 1\n")
    code, _, err = run_eval(capsys, est, bad)
    assert code != 0 and str(bad) in err and len(err.strip().splitlines()) == 1


def test_no_overlap_in_time(pair, tmp_path, capsys):
    gt, _ = pair
    late = tmp_path / "late.txt"
    write_tum(late, Trajectory(np.arange(10) + 5e9, np.zeros((10, 3)), np.tile([0, 0, 0, 1.0], (10, 1))))
    code, _, err = run_eval(capsys, late, gt)
    assert code != 0 and "no overlap in time" in err and str(late) in err and len(err.strip().splitlines()) == 1


def test_fewer_than_three_matched_poses_cannot_be_aligned(pair, tmp_path, capsys):
    gt, est = pair
    two = tmp_path / "two.txt"
    lines = [line for line in est.read_text().splitlines() if not line.startswith("#")]
    two.write_text("\n".join(lines[:2]) + "\n")
    code, out, err = run_eval(capsys, two, gt)  # unaligned APE of 2 poses is fine
    assert code == 0 and "2 of 2" in out
    code, _, err = run_eval(capsys, two, gt, "-a")
    assert code != 0 and "at least 3" in err and str(two) in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "args, message",
    [
        (["-a", "--align-origin"], "cannot be combined"),
        (["-r", "point-distance-ratio"], "add --rpe"),
        (["-r", "rotation"], "unknown pose relation"),
        (["--n-to-align", "2", "-a"], "at least 3"),
        (["--rpe", "--delta", "1.5"], "whole number"),
        (["--rpe", "--delta-unit", "km"], "unknown delta unit"),
    ],
)
def test_option_problems_are_usage_errors(pair, capsys, args, message):
    gt, est = pair
    code, _, err = run_eval(capsys, est, gt, *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_only_one_path_is_a_usage_error(pair, capsys):
    gt, _ = pair
    code, _, err = run_eval(capsys, gt)
    assert code == 2 and "at least one estimate" in err


def test_folder_without_ground_truth_is_a_one_line_error(pair, tmp_path, capsys):
    _, est = pair
    folder = tmp_path / "not_a_dataset"
    folder.mkdir()
    code, _, err = run_eval(capsys, est, folder)
    assert code != 0 and str(folder) in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_process_exit_code_and_output(pair):
    gt, est = pair
    ok = subprocess.run(
        [sys.executable, "-m", "loss_slam_cli", "eval", str(est), str(gt), "-as"], capture_output=True, text=True
    )
    assert ok.returncode == 0 and "Sim(3)" in ok.stdout and "rmse" in ok.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "loss_slam_cli", "eval", str(est), str(gt) + ".missing"], capture_output=True, text=True
    )
    assert bad.returncode != 0 and "no such file" in bad.stderr and "Traceback" not in bad.stderr


def _tiny_tum_folder(folder, gt_path):
    """A TUM RGB-D folder with two 8x6 frames and the ground truth of `pair`."""
    import cv2
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    stamps = [float(line.split()[0]) for line in gt_path.read_text().splitlines()[:2] if not line.startswith("#")]
    rgb_lines, depth_lines = [], []
    for k, t in enumerate(stamps):
        cv2.imwrite(str(folder / "rgb" / f"{k}.png"), np.full((6, 8, 3), 40 * k, np.uint8))
        cv2.imwrite(str(folder / "depth" / f"{k}.png"), np.full((6, 8), 5000, np.uint16))
        rgb_lines.append(f"{t:.6f} rgb/{k}.png")
        depth_lines.append(f"{t:.6f} depth/{k}.png")
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (folder / "groundtruth.txt").write_text(gt_path.read_text())


def test_ground_truth_from_a_dataset_folder(pair, tmp_path, capsys):
    gt, est = pair
    folder = tmp_path / "rgbd_dataset_freiburg1_tiny"
    _tiny_tum_folder(folder, gt)
    code, _, err = run_eval(capsys, est, folder, "-as", "--json", tmp_path / "folder.json")
    assert code == 0, err
    code, _, err = run_eval(capsys, est, gt, "-as", "--json", tmp_path / "file.json")
    from_folder = json.loads((tmp_path / "folder.json").read_text())["results"][0]
    from_file = json.loads((tmp_path / "file.json").read_text())["results"][0]
    assert from_folder == from_file
