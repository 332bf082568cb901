"""RunLock: one writer per run folder, a second one told who holds it; the lock dies with its holder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from loss_slam_cli.errors import InputError
from loss_slam_cli.run_lock import LOCK_FILE, RunLock, RunLockedError

HOLDER = textwrap.dedent("""
    import sys, time
    from loss_slam_cli.run_lock import RunLock
    with RunLock(sys.argv[1], command="loss-slam extract data --out run"):
        print("locked", flush=True)
        sys.stdin.readline()
""")


def hold(run_dir):
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(run_dir)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_gets_one_line_naming_the_holder(tmp_path):
    run = tmp_path / "run"
    proc = hold(run)
    try:
        with pytest.raises(RunLockedError) as err:
            RunLock(run).acquire()
        message = str(err.value)
        assert "\n" not in message and str(run) in message
        assert f"pid {proc.pid}" in message and "loss-slam extract data --out run" in message
    finally:
        proc.communicate("\n", timeout=30)
    with RunLock(run):  # released when the holder finished
        assert (run / LOCK_FILE).is_file()


def test_a_killed_holder_leaves_no_lock(tmp_path):
    run = tmp_path / "run"
    proc = hold(run)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert (run / LOCK_FILE).exists()  # the file stays, the lock does not
    with RunLock(run):
        pass


def test_reentrant_in_one_process_and_released_by_the_outermost(tmp_path):
    run = tmp_path / "run"
    with RunLock(run):
        with RunLock(run):
            pass
        # still held: another process cannot take it
        code = subprocess.run([sys.executable, "-c", "import sys; from loss_slam_cli.run_lock import RunLock\n"
                               "try:\n    RunLock(sys.argv[1]).acquire()\nexcept Exception as e:\n    print(e); sys.exit(3)",
                               str(run)], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        assert code.returncode == 3 and f"pid {os.getpid()}" in code.stdout
    with RunLock(run):
        pass


def test_run_folder_that_is_a_file_or_cannot_hold_a_lock(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(InputError, match="is a file, expected a run folder"):
        RunLock(afile).acquire()
    blocked = tmp_path / "blocked"
    (blocked / LOCK_FILE).mkdir(parents=True)  # unwritable whoever runs the test (root ignores file modes)
    with pytest.raises(InputError, match=r"cannot write the run folder's lock file \.lock \(Is a directory\)"):
        RunLock(blocked).acquire()
