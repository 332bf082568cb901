"""The back end's per-keyframe work follows what the keyframe sees, not the size of the map (issue 15).

Counted, not timed (robust on a busy machine): the landmarks whose estimate the gates read, the keys of the
one joint-marginal query and the candidates in the search radius, per keyframe, on one corridor with a small
map and with the same map plus 200 landmarks far from the camera's path. The full refresh of the spatial
index every `grid_refresh_every` keyframes is the one step that reads every landmark (amortised over them).
"""

import numpy as np
from slam_helpers import LATENT_DIM, corridor, noisy_odometry, obj, params, with_extra

import loss_slam_cli.slam.association as association
from loss_slam_cli.detections import Detection
from loss_slam_cli.pipeline.backend_loop import odometry_noise
from loss_slam_cli.slam.backend import Backend
from loss_slam_cli.slam.graph import IncrementalGraph

FAR = 200
REFRESH = 10
POINT, JOINT, GATE = IncrementalGraph.point, IncrementalGraph.joint_marginal, association.gate_frame


def far_detections(n: int, seed: int = 5) -> list[Detection]:
    """n detections 20-40 m ahead of the first pose (the corridor never comes within the search radius)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = np.array([rng.uniform(-8, 8), rng.uniform(-3, 3), rng.uniform(20, 40)])  # camera frame, z ahead
        latent = rng.standard_normal(LATENT_DIM)
        r = float(np.linalg.norm(p))
        out.append(Detection(latent=latent / np.linalg.norm(latent), pixel=(160.0, 120.0), bbox=(150, 110, 170, 130),
                             area=400, bearing=p / r, range=r, point=p))
    return out


def per_keyframe_counts(frames, odometry, monkeypatch) -> tuple[list[dict[str, int]], int]:
    counts: list[dict[str, int]] = []
    point, joint, gate = POINT, JOINT, GATE  # the real ones (a second call must not wrap the first's wrappers)

    def counted_point(self, j):
        counts[-1]["points"] += 1
        return point(self, j)

    def counted_joint(self, keys):
        counts[-1]["marginal_keys"] += len(keys)
        return joint(self, keys)

    def counted_gate(*args, **kwargs):
        c = args[9]
        before = c.in_radius
        out = gate(*args, **kwargs)
        counts[-1]["in_radius"] += c.in_radius - before
        return out

    monkeypatch.setattr(IncrementalGraph, "point", counted_point)
    monkeypatch.setattr(IncrementalGraph, "joint_marginal", counted_joint)
    monkeypatch.setattr("loss_slam_cli.slam.backend.gate_frame", counted_gate)
    backend = Backend(params(confirm_observations=1, grid_refresh_every=REFRESH, merge=False), LATENT_DIM, odometry_noise(odometry))
    for k, frame in enumerate(frames):
        counts.append({"points": 0, "marginal_keys": 0, "in_radius": 0})
        backend.add_keyframe(frame.timestamp, odometry.poses[k], frame.objects, frame.frame_index)
    return counts, backend.landmark_count


def test_per_keyframe_gate_work_does_not_grow_with_far_landmarks(monkeypatch):
    objects = [obj(k + 1, k + 1, -0.8 + 0.6 * k, 2.5 + 0.3 * (k % 2), 0.25) for k in range(8)]
    gt, frames = corridor(objects, n_frames=40, step=0.08)
    odometry = noisy_odometry(gt, 2.0, seed=4)
    small, n_small = per_keyframe_counts(frames, odometry, monkeypatch)
    big, n_big = per_keyframe_counts(with_extra(frames, {0: far_detections(FAR)}), odometry, monkeypatch)
    assert n_big == n_small + FAR  # the far landmarks are on the map (confirmed at once)
    assert sum(c["marginal_keys"] for c in small) > 40  # the gates did work
    for k in range(1, len(frames)):
        refresh = (k + 1) % REFRESH == 0
        for what in ("marginal_keys", "in_radius"):
            assert big[k][what] == small[k][what], (k, what, small[k], big[k])
        if refresh:  # the full refresh reads every live landmark, the far ones too
            assert big[k]["points"] == small[k]["points"] + FAR, (k, small[k], big[k])
        else:
            assert big[k]["points"] == small[k]["points"], (k, small[k], big[k])
