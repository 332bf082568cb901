"""segment_frame on the sim's rendered RGB-D views (textured 3-D objects, Kinect-like depth noise)."""

import numpy as np
import pytest

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.segment.instances import erode
from loss_slam_cli.segment.open_set import segment_frame
from loss_slam_cli.segment.oracle_features import oracle_features
from loss_slam_cli.segment.resample import resize_nearest

import loss_slam_cli.sim.render as sim
from loss_slam_cli.sim.path import loop_trajectory  # noqa: E402
from loss_slam_cli.sim.world import make_world  # noqa: E402

WIDTH, HEIGHT = 320, 240


def on_border(mask):
    return mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()


@pytest.fixture(scope="module")
def views():
    world = make_world(1)
    K = sim.default_intrinsics(WIDTH, HEIGHT)
    poses = loop_trajectory(20, loops=1).poses()
    rng = np.random.default_rng(0)
    out = []
    for i in (0, 2, 10):
        rgb, depth, ids = sim.render(world, poses[i], K, WIDTH, HEIGHT, rng)
        true_z = sim.cast(world, poses[i], K, WIDTH, HEIGHT).z
        out.append((rgb, depth, ids.astype(np.int64), true_z, K, i))
    return out


def test_sim_detections_have_true_masks_and_surface_depth(views):
    """The authors' algorithm: every detection is one object (IoU >= 0.8) at its surface depth; most eligible
    objects are found.

    Not all: on sim views the elbow can stop before every small object has its own cluster, and an object
    that shares a cluster with a neighbour touching the border goes with it (the paper's algorithm).
    `paper`'s region GrabCut (<= 8,192 px, 3 iterations, the other salient clusters never background) does not
    hold this on these oracle clusters: two of the seven masks grow into a neighbour (IoU 0.66, 0.73) and one
    point lies 4 cm off its surface (docs/segment.md, "Region GrabCut")."""
    cfg = SegmentConfig(preset="authors")
    a, b, z0 = sim.DEFAULT_PARAMS.depth_noise
    found = eligible = 0
    for rgb, depth, ids, true_z, K, index in views:
        features = oracle_features(ids, frame_index=index, seed=index)
        dets, debug = segment_frame(rgb, depth, K, features, cfg)
        expected = {int(g) for g in np.unique(ids) if g > 0 and (ids == g).sum() >= cfg.min_area and not on_border(ids == g)}
        masks = [resize_nearest(inst.mask, ids.shape) for inst, ok in zip(debug.instances, debug.lifted) if ok]
        assert len(masks) == len(dets) and dets
        seen = set()
        for mask, det in zip(masks, dets):
            g = int(np.bincount(ids[mask]).argmax())
            truth = ids == g
            assert g > 0 and g not in seen
            seen.add(g)
            assert (mask & truth).sum() / (mask | truth).sum() >= 0.8
            # the robust depth is the object's surface depth within the sensor noise at that depth (compared
            # with the noise-free depth over the same core of the true mask: curved objects are not flat)
            surface = float(np.median(true_z[erode(truth, cfg.erosion_kernel)]))
            sigma = a + b * (surface - z0) ** 2
            assert abs(det.point[2] - surface) <= 2 * sigma, (g, det.point[2], surface)
        found += len(seen & expected)
        eligible += len(expected)
    assert eligible >= 6 and found >= 0.75 * eligible
