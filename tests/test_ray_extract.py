"""`extract --ray`: encoder actors on a real local Ray instance (2 CPUs) write the same feature files, byte
for byte, as a serial run, and resume an interrupted store the same way."""

import json

import pytest

from extract_helpers import save_checkpoint, store_bytes, tiny_vit, write_tum_folder
from loss_slam_cli.cli import main
from ray_helpers import ray_cluster  # noqa: F401 - the shared Ray instance


def cli(capsys, *args):
    with pytest.raises(SystemExit) as exited:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return exited.value.code, " ".join(out.out.split()), out.err  # rich wraps long lines


def command(dataset, run, weights, *extra):
    return ["extract", dataset, "--run", run, "--encoder", "vit", "--weights", weights, "--load-size", "48",
            "--dtype", "float32", "--every", "1", "--batch-size", "2", "--no-progress", *extra]  # fmt: skip


@pytest.fixture
def one_thread():
    """torch with 1 thread here, so that the 2-CPU Ray instance holds 2 encoder actors (each computes with the
    driver's thread count: torch's CPU results depend on it)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_extract_on_ray_actors_writes_the_serial_files_and_resumes(tmp_path, capsys, ray_cluster, one_thread):
    weights = save_checkpoint(tiny_vit(), tmp_path / "tiny.pth", arch=True)
    data = write_tum_folder(tmp_path / "tum", n=20)
    code, _, err = cli(capsys, *command(data, tmp_path / "serial", weights))
    assert code == 0, err
    code, out, err = cli(capsys, *command(data, tmp_path / "ray", weights, "--ray", "local"))
    assert code == 0, err
    assert "20 encoded" in out
    serial, on_ray = store_bytes(tmp_path / "serial"), store_bytes(tmp_path / "ray")
    assert len(serial) == 21 and serial == on_ray  # 20 frame files and the manifest

    features = tmp_path / "ray" / "features"
    frames = sorted(p for p in features.iterdir() if p.name != "manifest.json")
    for p in frames[3:6]:  # a killed run: three frames never written, one cut short
        p.unlink()
    frames[10].write_bytes(frames[10].read_bytes()[:100])
    code, out, err = cli(capsys, *command(data, tmp_path / "ray", weights, "--ray", "local"))
    assert code == 0, err
    assert "4 encoded, 16 kept" in out
    assert store_bytes(tmp_path / "ray") == serial
    assert json.loads((features / "manifest.json").read_text())["complete"]


def test_missing_weights_on_ray_is_the_serial_one_line_error(tmp_path, capsys, ray_cluster):
    data = write_tum_folder(tmp_path / "tum", n=2)
    code, _, err = cli(capsys, *command(data, tmp_path / "run", tmp_path / "nope.pth", "--ray", "local"))
    assert code != 0 and len(err.strip().splitlines()) == 1 and "nope.pth" in err, err
