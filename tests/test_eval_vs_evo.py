"""`evaluate` against evo itself: every statistic to 1e-9 relative, on generated trajectories.

Both programs read the same TUM files; evo runs the way `evo_ape tum GT EST` / `evo_rpe tum GT EST` does.
"""

from __future__ import annotations

import numpy as np
import pytest

from eval_helpers import assert_close, assert_stats_equal, evo_result, scenarios, write_pair
from loss_slam_cli.evaluate import EvalOptions, PoseRelation, evaluate
from loss_slam_cli.trajectory import read_tum

import evo  # noqa: F401  (a test dependency: missing evo fails, never skips)

SCENARIOS = {s.name: s for s in scenarios()}

ALIGNMENTS = {
    "none": {},
    "se3": {"align": True},
    "sim3": {"align": True, "correct_scale": True},
    "scale": {"correct_scale": True},
    "origin": {"align_origin": True},
    "scale+origin": {"correct_scale": True, "align_origin": True},
    "se3-first-40": {"align": True, "n_to_align": 40},
    "scale-first-25": {"correct_scale": True, "n_to_align": 25},
}

APE_RELATIONS = [
    PoseRelation.TRANSLATION,
    PoseRelation.ROTATION_ANGLE_DEG,
    PoseRelation.ROTATION_ANGLE_RAD,
    PoseRelation.ROTATION_PART,
    PoseRelation.FULL,
    PoseRelation.POINT_DISTANCE,
]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("evo_pairs")
    return {name: write_pair(folder, s) for name, s in SCENARIOS.items()}


def _ours(gt_path, est_path, **options):
    return evaluate(read_tum(gt_path), read_tum(est_path), EvalOptions(**options))


def _check_against_evo(mine_metric, evo_res, what):
    assert_stats_equal(mine_metric.statistics.as_dict(), evo_res.stats, what)
    theirs = evo_res.np_arrays["error_array"]
    assert len(mine_metric.errors) == len(theirs)
    scale = np.max(np.abs(theirs)) if len(theirs) else 1.0
    assert np.allclose(mine_metric.errors, theirs, rtol=1e-9, atol=1e-12 * max(scale, 1.0)), what


@pytest.mark.parametrize("alignment", list(ALIGNMENTS))
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_ape_statistics_equal_evo_for_every_alignment_and_relation(files, scenario, alignment):
    gt_path, est_path = files[scenario]
    t_offset = SCENARIOS[scenario].t_offset
    align_kw = ALIGNMENTS[alignment]
    for relation in APE_RELATIONS:
        what = f"{scenario}/{alignment}/{relation.value}"
        theirs = evo_result(gt_path, est_path, relation=relation.value, t_offset=t_offset, **align_kw)
        mine = _ours(gt_path, est_path, pose_relation=relation, t_offset=t_offset, **align_kw)
        assert mine.matched_poses == len(theirs.np_arrays["timestamps"]), what
        assert np.array_equal(mine.association.estimate.timestamps, theirs.np_arrays["timestamps"]), what
        _check_against_evo(mine.ape, theirs, what)
        if alignment in ("se3", "sim3", "origin", "se3-first-40"):
            # evo reports the Sim(3) it applied; for scale-only it reports an unapplied rotation too
            assert np.allclose(
                mine.alignment.matrix, theirs.np_arrays["alignment_transformation_sim3"], rtol=1e-9, atol=1e-12
            )
        if "scale" in alignment or alignment == "sim3":
            evo_scale = np.cbrt(np.linalg.det(theirs.np_arrays["alignment_transformation_sim3"][:3, :3]))
            if alignment != "scale+origin":
                assert_close(mine.alignment.scale, evo_scale, f"{what} scale")


RPE_DELTAS = {
    "1-frame": {"delta": 1, "delta_unit": "f"},
    "7-frames": {"delta": 7, "delta_unit": "f"},
    "5-frames-all": {"delta": 5, "delta_unit": "f", "all_pairs": True},
    "0.3m": {"delta": 0.3, "delta_unit": "m"},
    "0.3m-all": {"delta": 0.3, "delta_unit": "m", "all_pairs": True},
    "0.5m-all-from-ref": {
        "delta": 0.5,
        "delta_unit": "m",
        "all_pairs": True,
        "pairs_from_reference": True,
        "delta_tol": 0.05,
    },
    "20deg": {"delta": 20, "delta_unit": "d"},
    "0.3rad-all": {"delta": 0.3, "delta_unit": "r", "all_pairs": True},
}


@pytest.mark.parametrize("delta", list(RPE_DELTAS))
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_rpe_statistics_equal_evo(files, scenario, delta):
    gt_path, est_path = files[scenario]
    t_offset = SCENARIOS[scenario].t_offset
    rpe = RPE_DELTAS[delta]
    # Sim(3): the scale changes the RPE translation and which pairs lie `delta` metres apart
    theirs = evo_result(gt_path, est_path, t_offset=t_offset, align=True, correct_scale=True, rpe=rpe)
    mine = _ours(gt_path, est_path, t_offset=t_offset, align=True, correct_scale=True, ape=False, rpe=True, **rpe)
    what = f"{scenario}/{delta}"
    assert mine.ape is None
    ours_j = mine.rpe.pairs[:, 1]
    assert np.array_equal(mine.association.estimate.timestamps[ours_j], theirs.np_arrays["timestamps"]), what
    _check_against_evo(mine.rpe, theirs, what)


RPE_RELATIONS = [
    PoseRelation.TRANSLATION,
    PoseRelation.ROTATION_ANGLE_DEG,
    PoseRelation.ROTATION_ANGLE_RAD,
    PoseRelation.ROTATION_PART,
    PoseRelation.FULL,
    PoseRelation.POINT_DISTANCE,
    PoseRelation.POINT_DISTANCE_RATIO,
]


@pytest.mark.parametrize("alignment", ["none", "scale", "origin"])
@pytest.mark.parametrize("relation", RPE_RELATIONS, ids=lambda r: r.value)
def test_rpe_relations_equal_evo(files, relation, alignment):
    gt_path, est_path = files["dropped"]
    for rpe in (RPE_DELTAS["1-frame"], RPE_DELTAS["0.3m-all"]):
        theirs = evo_result(gt_path, est_path, relation=relation.value, rpe=rpe, **ALIGNMENTS[alignment])
        mine = _ours(gt_path, est_path, pose_relation=relation, ape=False, rpe=True, **rpe, **ALIGNMENTS[alignment])
        _check_against_evo(mine.rpe, theirs, f"{relation.value}/{rpe}/{alignment}")


@pytest.mark.parametrize(
    "window", [(None, 1_305_031_106.0), (1_305_031_103.5, None), (1_305_031_103.0, 1_305_031_107.25)]
)
def test_time_range_and_max_diff_equal_evo(files, window):
    gt_path, est_path = files["noisy"]
    t_start, t_end = window
    for t_max_diff in (0.002, 0.01, 0.05):
        kw = dict(t_start=t_start, t_end=t_end, t_max_diff=t_max_diff, align=True)
        theirs = evo_result(gt_path, est_path, **kw)
        mine = _ours(gt_path, est_path, **kw)
        assert np.array_equal(mine.association.estimate.timestamps, theirs.np_arrays["timestamps"])
        _check_against_evo(mine.ape, theirs, f"{window}/{t_max_diff}")


def test_real_looking_stamps_with_fractional_offsets_equal_evo(files):
    gt_path, est_path = files["offset"]
    for t_offset in (-0.25, -0.2455, -0.26):
        theirs = evo_result(gt_path, est_path, t_offset=t_offset, align=True, correct_scale=True)
        mine = _ours(gt_path, est_path, t_offset=t_offset, align=True, correct_scale=True)
        assert mine.matched_poses == len(theirs.np_arrays["timestamps"])
        _check_against_evo(mine.ape, theirs, f"offset {t_offset}")
