"""The latent breaks ties, it does not veto a lone match: [slam] alpha_unambiguous on worlds made for it."""

import pytest

from loss_slam_cli.errors import UsageError
from loss_slam_cli.slam.latent_gate import gate_alpha_unambiguous
from slam_helpers import corridor, landmark_of, noisy_odometry, obj, restyle, run, view_latents

FLOOR = 0.3  # under alpha (the oracle fallback 0.8), over the looks that must stay apart below


def changing_look(cosine: float, objects):
    """The objects seen along the corridor; object 1 looks like u for 30 keyframes, then like w (cos(u, w) = cosine)."""
    u, w, _ = view_latents(cosine)
    gt, dets = corridor(objects, 60, step=0.05)
    return gt, restyle(dets, lambda k, d: w if (k >= 30 and d.gt_object_id == 1) else u)


def test_a_lone_match_under_alpha_is_accepted_and_an_off_rule_makes_a_second_landmark():
    gt, dets = changing_look(0.5, [obj(1, 1, 1.0, 2.5)])
    odometry = noisy_odometry(gt, 2, seed=0)
    vetoed = run(dets, odometry, "em", merge=False, alpha_unambiguous="off")
    assert len(landmark_of(vetoed, 1)) == 2 and vetoed.gate_counts.accepted_unambiguous == 0
    lone = run(dets, odometry, "em", merge=False, alpha_unambiguous=FLOOR)
    assert len(landmark_of(lone, 1)) == 1 and len(lone.landmarks) == 1
    assert lone.gate_counts.accepted_unambiguous > 0
    assert lone.gate_counts.accepted_unambiguous <= lone.gate_counts.rejected_latent


def test_a_look_under_the_floor_still_vetoes():
    # A is seen first, then only B 10 cm behind it, looking different (cos 0.1 < FLOOR): two objects
    u, w, _ = view_latents(0.1)
    gt, dets = corridor([obj(1, 1, 1.0, 2.5, 0.15), obj(2, 2, 1.0, 2.6, 0.15)], 60, step=0.07,
                        visible=lambda i, o: (o.id == 1) == (i < 30))
    dets = restyle(dets, lambda k, d: u if d.gt_object_id == 1 else w)
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", merge=False, alpha_unambiguous=FLOOR)
    assert landmark_of(result, 1).isdisjoint(landmark_of(result, 2))
    assert result.gate_counts.accepted_unambiguous == 0


def test_two_landmarks_inside_the_gate_keep_the_veto():
    # same-looking A and B 25 cm apart with a large assumed noise: after keyframe 30 object 1 looks like w
    # (under alpha, over the floor) and both landmarks are inside its Mahalanobis gate: no tie to break
    noise = {"pixel_sigma": 25.0, "range_sigma": 0.3, "merge": False, "alpha_unambiguous": FLOOR}
    gt, dets = changing_look(0.5, [obj(1, 1, 1.0, 2.5), obj(2, 1, 1.25, 2.5)])
    result = run(dets, noisy_odometry(gt, 2, seed=0), "em", **noise)
    late = {o.landmark for o in result.observations if o.gt_object_id == 1 and o.keyframe >= 30}
    early = {o.landmark for o in result.observations if o.keyframe < 30}
    assert late.isdisjoint(early)


def test_alpha_unambiguous_auto_follows_the_measured_statistics():
    stats = {"encoder": "classic", "latent": {"alpha": 0.72, "other_looking_neighbour_cosine": {"q10": 0.16, "q50": 0.67}}}
    assert gate_alpha_unambiguous("auto", stats)[0] == 0.16
    assert gate_alpha_unambiguous("auto", None)[0] is None  # the oracle's latents: alpha vetoes
    assert gate_alpha_unambiguous("off", stats)[0] is None
    assert gate_alpha_unambiguous(0.25, None) == (0.25, "given")
    with pytest.raises(UsageError, match="alpha_unambiguous"):
        gate_alpha_unambiguous("sometimes", stats)
    with pytest.raises(UsageError, match="alpha_unambiguous"):
        gate_alpha_unambiguous(1.5, stats)
