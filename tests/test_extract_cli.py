"""`loss-slam extract` end to end on a TUM folder: outputs, one-line errors, and resume after a kill."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time

import pytest

from extract_helpers import save_checkpoint, store_bytes, tiny_vit, vits8_file, write_tum_folder  # noqa: F401
from loss_slam_cli.cli import main
from loss_slam_cli.encoder import official


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    return save_checkpoint(tiny_vit(), tmp_path_factory.mktemp("tiny") / "tiny.pth", arch=True)


def cli(capsys, *args) -> tuple[int, str, str]:
    """The CLI in this process (a subprocess would spend seconds importing torch): exit code, stdout, stderr."""
    with pytest.raises(SystemExit) as exited:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return exited.value.code, out.out, out.err


def command(dataset, out, weights, *extra):
    return ["extract", dataset, "--out", out, "--encoder", "vit", "--weights", weights, "--load-size", "48",
            "--dtype", "float32", *extra]  # fmt: skip


def test_extract_a_tum_folder(tmp_path, tiny_file, capsys):
    data = write_tum_folder(tmp_path / "tum", n=16, rate_hz=30.0)
    code, out, err = cli(capsys, *command(data, tmp_path / "run", tiny_file))
    assert code == 0, err
    assert "3 keyframes of 16 frames" in " ".join(out.split()) and "frames/s" in err
    m = json.loads((tmp_path / "run" / "features" / "manifest.json").read_text())
    assert m["frames"] == [0, 6, 12] and m["dataset"] == {"path": str(data.resolve()), "format": "tum", "frames": 16}
    assert m["complete"] and m["encoder"]["load_size"] == 48

    code, out, err = cli(capsys, *command(data, tmp_path / "run", tiny_file, "--stride", "8", "--no-progress"))
    assert code == 2 and len(err.strip().splitlines()) == 1  # the run's record: a contradicting option is a usage error
    assert "run.json" in err and "--stride ([extract] stride) is 0 in this run, 8 now" in err and "--overwrite" in err

    code, out, err = cli(capsys, *command(data, tmp_path / "run", tiny_file, "--stride", "8", "--overwrite", "--every", "5"))
    assert code == 0 and "4 keyframes of 16 frames" in " ".join(out.split())


def test_option_and_weight_errors_are_one_line(tmp_path, tiny_file, capsys, monkeypatch):
    data = write_tum_folder(tmp_path / "tum", n=2)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty_torch_home"))
    paper = tmp_path / "paper.toml"
    paper.write_text('[extract]\nencoder = "dino_vits8"\n')  # named in a config file: no implied download
    code, _, err = cli(capsys, "--config", paper, "extract", data, "--out", tmp_path / "run")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "no weights for dino_vits8" in err and "--weights" in err
    code, _, err = cli(capsys, "extract", data, "--out", tmp_path / "run", "--weights", tmp_path / "nope.pth")
    assert code == 1 and "nope.pth: no such weights file" in err
    code, _, err = cli(capsys, *command(data, tmp_path / "run", tiny_file, "--saliency-heads", "0,x"))
    assert code == 2 and "--saliency-heads '0,x'" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli(capsys, *command(data, tmp_path / "run", tiny_file, "--preset", "fastest"))
    assert code == 2 and "unknown preset 'fastest'" in err


def test_default_encoder_without_dino_weights_is_the_offline_one_with_a_notice(tmp_path, capsys, monkeypatch):
    from loss_slam_cli.encoder.registry import OFFLINE_ENCODER

    data = write_tum_folder(tmp_path / "tum", n=2)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty_torch_home"))
    code, _, err = cli(capsys, "extract", data, "--out", tmp_path / "run", "--every", "1", "--no-progress")
    assert code == 0, err
    notes = [line for line in err.splitlines() if line.startswith("loss-slam: note:")]
    assert len(notes) == 1 and f"offline encoder '{OFFLINE_ENCODER}'" in notes[0]
    manifest = json.loads((tmp_path / "run" / "features" / "manifest.json").read_text())
    assert manifest["encoder"]["name"] == OFFLINE_ENCODER


def test_resume_after_kill_gives_identical_files(tmp_path, tiny_file, capsys):
    data = write_tum_folder(tmp_path / "tum", n=40)
    args = command(data, tmp_path / "killed", tiny_file, "--every", "1")
    proc = subprocess.Popen([sys.executable, "-m", "loss_slam_cli", *map(str, args)], stderr=subprocess.DEVNULL)
    features = tmp_path / "killed" / "features"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(features.glob("frame_*.npz"))) < 3:
        assert proc.poll() is None, "extraction ended before it could be interrupted"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    written = len(list(features.glob("frame_*.npz")))
    assert 3 <= written < 40, written
    assert json.loads((features / "manifest.json").read_text())["complete"] is False

    code, out, err = cli(capsys, *args)
    assert code == 0, err
    assert f"{40 - written} encoded, {written} kept" in " ".join(out.split())
    code, _, err = cli(capsys, *command(data, tmp_path / "clean", tiny_file, "--every", "1"))
    assert code == 0, err
    assert store_bytes(tmp_path / "killed") == store_bytes(tmp_path / "clean")


def test_naming_a_dino_encoder_downloads_its_weights(tmp_path, vits8_file, capsys, monkeypatch):
    """`--encoder dino_vits8` with nothing local fetches the official file (here from a file:// release copy)."""
    release = tmp_path / "release" / "dino_deitsmall8_pretrain"
    release.mkdir(parents=True)
    shutil.copyfile(vits8_file, release / "dino_deitsmall8_pretrain.pth")
    monkeypatch.setattr(official, "DINO_URL_ROOT", (tmp_path / "release").as_uri() + "/")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    data = write_tum_folder(tmp_path / "tum", n=1)
    code, _, err = cli(capsys, "extract", data, "--out", tmp_path / "offline", "--no-progress")
    assert code == 0 and "--download" in err  # the default encoder never downloads unasked: it notes the fallback
    assert not (tmp_path / "torch_home" / "hub" / "checkpoints" / "dino_deitsmall8_pretrain.pth").exists()
    code, out, err = cli(capsys, "extract", data, "--out", tmp_path / "run", "--encoder", "dino_vits8",
                         "--load-size", "32", "--no-progress")  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "torch_home" / "hub" / "checkpoints" / "dino_deitsmall8_pretrain.pth").is_file()
    m = json.loads((tmp_path / "run" / "features" / "manifest.json").read_text())
    assert m["runtime"]["weights"]["source"] == "download" and m["encoder"]["descriptor_dim"] == 384
