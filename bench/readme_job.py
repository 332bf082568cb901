"""The README's main job as a user runs it: `loss-slam slam sample_data/sim_room --backend em` from an empty run folder.

    python bench/readme_job.py [--runs 3] [--against /path/to/other/tree] [--out bench/results/readme_job.json]

Each run is a fresh process (`python -m loss_slam_cli`, imports included), so this is what the issue's goals
name: the whole job (wall clock and the child's CPU, user + system) and the first estimate, the time from the
command's start to the slam progress line that reports the first keyframe on stderr. With `--against`, the other
tree's runs alternate with this tree's (PYTHONPATH = the tree; which goes first swaps every round) and each
tree's trajectory.tum, landmarks.json and associations.jsonl are compared with its first run's bytes (the run
folder's path in their headers written as RUN). The load average is recorded per run: only ratios taken in one
run compare.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine_info  # noqa: E402

from loss_slam_cli.atomic import write_text_atomic  # noqa: E402

HERE = Path(__file__).resolve().parents[1]
COMPARED = ("trajectory.tum", "landmarks.json", "associations.jsonl")
FIRST_KEYFRAME = re.compile(r"slam .*: 1/\d+ keyframes")


def one_run(tree: Path, run: Path) -> dict:
    """One job in a fresh process: first estimate, wall, CPU, peak RSS, exit code, digests of the outputs."""
    shutil.rmtree(run, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "loss_slam_cli", "slam", str(tree / "sample_data" / "sim_room"),
           "--backend", "em", "--run", str(run)]
    load = os.getloadavg()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=run.parent, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    first = None
    for line in proc.stderr:
        if first is None and FIRST_KEYFRAME.search(line):
            first = time.monotonic() - t0
    proc.stderr.close()
    _, status, usage = os.wait4(proc.pid, 0)  # the child's own CPU and peak RSS
    wall = time.monotonic() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "first_estimate_s": None if first is None else round(first, 2),
        "wall_s": round(wall, 2),
        "cpu_s": round(usage.ru_utime + usage.ru_stime, 1),
        "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),
        "rc": proc.returncode,
        "load_average_at_start": [round(x, 2) for x in load],
        "digests": {name: _digest(run / name, run) for name in COMPARED if (run / name).is_file()},
    }


def _digest(path: Path, run: Path) -> str:
    """sha256 of the file with the run folder's path (in the headers) written as RUN."""
    return hashlib.sha256(path.read_bytes().replace(str(run).encode(), b"RUN")).hexdigest()[:16]


def summary(runs: list[dict]) -> dict:
    def median(key: str) -> float | None:
        values = [r[key] for r in runs if r[key] is not None]
        return statistics.median(values) if values else None

    return {"runs": runs, "first_estimate_s_median": median("first_estimate_s"), "wall_s_median": median("wall_s"),
            "cpu_s_median": median("cpu_s"), "all_exit_0": all(r["rc"] == 0 for r in runs),
            "outputs_identical_between_runs": all(r["digests"] == runs[0]["digests"] for r in runs)}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3, help="runs per tree")
    ap.add_argument("--against", default="", help="another source tree (a checkout's root) to alternate with")
    ap.add_argument("--out", default=str(HERE / "bench" / "results" / "readme_job.json"))
    args = ap.parse_args(argv)

    info = machine_info()
    trees = {"this": HERE} | ({"against": Path(args.against).resolve()} if args.against else {})
    results: dict[str, list[dict]] = {name: [] for name in trees}
    with tempfile.TemporaryDirectory(prefix="readme-job-") as work:
        for i in range(args.runs):
            order = list(trees) if i % 2 == 0 else list(trees)[::-1]
            for name in order:
                results[name].append(one_run(trees[name], Path(work) / f"{name}-{i}"))
                print(name, i, json.dumps({k: v for k, v in results[name][-1].items() if k != "digests"}), flush=True)
    out = {
        "benchmark": "the README's main job by the CLI (loss-slam slam sample_data/sim_room --backend em), "
                     "from an empty run folder, a fresh process per run",
        "goals": {"wall": "< 45 s on 2 quiet cores", "first estimate": "<= 5 s after the command's start"},
        "trees": {name: str(path) for name, path in trees.items()},
        **{name: summary(runs) for name, runs in results.items()},
        "machine": {**info, "load_average_at_end": [round(x, 2) for x in os.getloadavg()]},
    }
    if args.against:
        out["same_outputs_as_against"] = results["this"][0]["digests"] == results["against"][0]["digests"]
    write_text_atomic(Path(args.out), json.dumps(out, indent=1) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
