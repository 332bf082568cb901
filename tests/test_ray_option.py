"""`--ray [ADDRESS]`: the flag alone means a local instance; an address is recognised, a dataset path is not one."""

import pytest

from loss_slam_cli.commands.ray_option import with_ray_address


@pytest.mark.parametrize("args, expected", [
    (["a.bag", "--ray"], ["a.bag", "--ray", "local"]),
    (["--ray", "a.bag", "b.bag"], ["--ray", "local", "a.bag", "b.bag"]),
    (["--ray", "--runs", "r", "a.bag"], ["--ray", "local", "--runs", "r", "a.bag"]),
    (["--ray", "auto", "a.bag"], ["--ray", "auto", "a.bag"]),
    (["--ray", "local"], ["--ray", "local"]),
    (["--ray", "10.0.0.5:6379", "a"], ["--ray", "10.0.0.5:6379", "a"]),
    (["--ray", "head-node.lab:6379"], ["--ray", "head-node.lab:6379"]),
    (["--ray", "ray://head:10001"], ["--ray", "ray://head:10001"]),
    (["--ray=auto", "a"], ["--ray=auto", "a"]),
    (["a", "--", "--ray"], ["a", "--", "--ray"]),
    (["a.bag"], ["a.bag"]),
])
def test_the_flag_alone_is_local_and_addresses_are_kept(args, expected):
    assert with_ray_address(args) == expected


def test_an_existing_path_that_looks_like_an_address_is_a_dataset(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "auto").mkdir()
    assert with_ray_address(["--ray", "auto"]) == ["--ray", "local", "auto"]


@pytest.mark.parametrize("command", [["batch"], ["experiment", "noise-sweep"], ["extract"]])
def test_help_shows_the_address_as_optional(capsys, command):
    from loss_slam_cli.cli import main

    with pytest.raises(SystemExit):
        main([*command, "--help"])
    assert "[ADDRESS]" in capsys.readouterr().out
