import subprocess
import sys

from loss_slam_cli import __version__


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "loss_slam_cli", *args], capture_output=True, text=True, cwd=cwd)


def test_version():
    r = run_cli("--version")
    assert r.returncode == 0
    assert r.stdout.strip() == f"loss-slam {__version__}"


def test_help_lists_every_command():
    r = run_cli("--help")
    assert r.returncode == 0
    for name in ["info", "sim", "extract", "segment", "slam", "eval", "dump-config"]:
        assert name in r.stdout


def test_dump_config_roundtrips_through_config_file(tmp_path):
    r = run_cli("dump-config")
    assert r.returncode == 0 and "[segment]" in r.stdout
    cfg = tmp_path / "c.toml"
    cfg.write_text(r.stdout.replace("saliency_threshold = 0.11", "saliency_threshold = 0.2"))
    r2 = run_cli("--config", str(cfg), "dump-config")
    assert r2.returncode == 0
    assert "saliency_threshold = 0.2" in r2.stdout


def test_bad_config_is_one_line_error(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[segment]\nno_such_option = 3\n")
    r = run_cli("--config", str(cfg), "dump-config")
    assert r.returncode != 0
    assert "no_such_option" in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
