"""The rich table `slam` prints at the end of a run (everything in it is also in report.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.table import Table


def summary_table(report: dict[str, Any], paths: dict[str, Path]) -> Table:
    title = f"slam: {report['backend'].upper()}{' geometric-only' if report['geometric_only'] else ''}, odometry {report['odometry']}"
    table = Table(title=title, show_header=False)
    kf = report["keyframes"]
    skipped = f", {kf['skipped_no_odometry']} skipped (no odometry)" if kf["skipped_no_odometry"] else ""
    if kf.get("skipped_realtime"):
        skipped += f", {kf['skipped_realtime']} skipped (real time: the pipeline was behind)"
    table.add_row("keyframes", f"{kf['used']} of {kf['total']}{skipped}")
    rt = report.get("realtime")
    if rt:
        lag = rt["lag_s"]
        table.add_row("real time", f"{rt['rate']:g}x the recording's pace, lag median {lag['median']:.2f} s, max {lag['max']:.2f} s"
                      if lag["median"] is not None else f"{rt['rate']:g}x the recording's pace")
    per, cpu = report["per_keyframe_ms"], report["per_keyframe_cpu_ms"]
    rate, cpu_rate = report["keyframes_per_second"], report["keyframes_per_cpu_second"]
    # keyframes_per_second is the loop's wall clock (with a streamed front end, the whole pipeline's);
    # the CPU figures are the back end's alone
    speed = f"{rate:.3g} keyframes/s" if rate else "-"
    if cpu_rate:
        speed += f" (back end: {cpu_rate:.3g} per CPU-second)"
    speed += f", back end median {per['median']:.2f} ms/keyframe"
    if cpu["last_over_first"]:
        speed += f", last 10 % / first 10 % (CPU): {cpu['last_over_first']:.2f}x"
    table.add_row("speed", speed)
    table.add_row("peak memory", f"{report['peak_rss_mb']:.0f} MB")
    a = report["associations"]
    table.add_row("landmarks", str(report["landmarks"]))
    table.add_row(
        "detections",
        f"{a['detections']}: {a['new_landmark']} new landmarks, {a['single_hypothesis']} single hypothesis, {a['mixture']} mixtures",
    )
    table.add_row("gates", f"{a['in_radius']} in radius, {a['rejected_latent']} rejected by latent, {a['rejected_mahalanobis']} by Mahalanobis")
    q = report.get("da_quality")
    if q:
        table.add_row(
            "DA vs ground truth",
            f"precision {q['precision']:.3f}, recall {q['recall']:.3f}, duplicates/object {q['duplicate_landmarks_per_object']:.2f}, "
            f"merged/landmark {q['merged_objects_per_landmark']:.2f} ({q['objects']} objects)",
        )
    ape = report.get("ape_vs_groundtruth")
    if ape:
        e, o = ape["estimate"], ape["odometry"]
        table.add_row("APE RMSE", f"estimate {_ape(e)}, odometry {_ape(o)}")
    for name, path in paths.items():
        table.add_row(name, str(path))
    return table


def _ape(ape: dict[str, float | None]) -> str:
    se3 = ape["se3_rmse_m"]
    return f"{ape['unaligned_rmse_m']:.3f} m (SE3-aligned {'-' if se3 is None else f'{se3:.3f}'})"
