"""segment/object_parts.py: the detections of a frame that are parts of one object become one detection."""

from __future__ import annotations

import numpy as np

from loss_slam_cli.detections import Detection, FrameDetections
from loss_slam_cli.segment.object_parts import PartRules, join_parts, part_rules

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])


def det(bbox, depth, area, cluster, gt=None, latent=None) -> Detection:
    x0, y0, x1, y1 = bbox
    u, v = (x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2
    ray = np.linalg.solve(K, [u, v, 1.0])
    point = ray * depth
    lat = np.eye(4)[cluster] if latent is None else latent
    return Detection(lat, (u, v), bbox, area, point / np.linalg.norm(point), float(np.linalg.norm(point)), point,
                     0.01 * (cluster + 1), cluster, 0.5, gt)


def frame(*dets: Detection) -> FrameDetections:
    return FrameDetections(3, 0.6, list(dets), (320, 240), 0)


def test_two_touching_parts_at_one_depth_become_one_detection():
    a = det((100, 100, 130, 140), 2.0, 900, 0, gt=7)
    b = det((130, 100, 150, 140), 2.05, 600, 1, gt=7)
    out, folded = join_parts(frame(a, b), PartRules())
    assert folded == 1 and len(out.objects) == 1
    j = out.objects[0]
    assert j.bbox == (100, 100, 150, 140) and j.area == 1500
    np.testing.assert_allclose(j.point, (900 * a.point + 600 * b.point) / 1500)
    np.testing.assert_allclose(j.bearing * j.range, j.point)
    assert abs(np.linalg.norm(j.bearing) - 1) < 1e-12
    np.testing.assert_allclose(j.pixel, ((900 * a.pixel[0] + 600 * b.pixel[0]) / 1500, a.pixel[1]))
    assert j.cluster == 0 and np.array_equal(j.latent, a.latent) and j.depth_spread == a.depth_spread
    assert j.gt_object_id == 7
    assert (out.frame_index, out.timestamp, out.image_size) == (3, 0.6, (320, 240))


def test_ground_truth_of_a_join_is_the_object_of_most_area():
    a = det((100, 100, 130, 140), 2.0, 500, 0, gt=4)
    b = det((128, 100, 150, 140), 2.0, 700, 1, gt=9)
    assert join_parts(frame(a, b), PartRules())[0].objects[0].gt_object_id == 9


def test_objects_with_background_between_them_stay_two():
    a = det((100, 100, 130, 140), 2.0, 900, 0)
    b = det((140, 100, 160, 140), 2.0, 600, 1)  # 10 px of background at 320 x 240 (contact: 2 px)
    out, folded = join_parts(frame(a, b), PartRules())
    assert folded == 0 and out.objects == [a, b]


def test_a_step_in_depth_is_two_objects():
    front = det((100, 100, 130, 140), 1.5, 900, 0)
    behind = det((125, 90, 160, 150), 1.9, 1200, 1)  # overlapping boxes, 0.4 m behind
    assert join_parts(frame(front, behind), PartRules())[1] == 0


def test_a_region_larger_than_an_object_is_not_a_part():
    obj = det((100, 100, 130, 140), 2.0, 900, 0)
    floor = det((0, 138, 319, 239), 2.05, 20000, 1)  # touches the object, same median depth, centroid far off
    assert float(np.linalg.norm(obj.point - floor.point)) > PartRules().max_extent
    assert join_parts(frame(obj, floor), PartRules())[1] == 0


def test_parts_chain_transitively_and_order_follows_the_first_part():
    lone = det((10, 10, 40, 40), 3.0, 800, 3)
    a = det((100, 100, 120, 140), 2.0, 400, 0)
    b = det((120, 100, 140, 140), 2.0, 500, 1)
    c = det((140, 100, 160, 140), 2.0, 450, 2)
    out, folded = join_parts(frame(a, lone, b, c), PartRules())
    assert folded == 2 and len(out.objects) == 2
    assert out.objects[0].bbox == (100, 100, 160, 140) and out.objects[0].cluster == 1
    assert out.objects[1] is lone


def test_contact_scales_with_the_image():
    a = det((100, 100, 130, 140), 2.0, 900, 0)
    b = det((133, 100, 150, 140), 2.0, 600, 1)  # 3 px apart
    small = FrameDetections(0, 0.0, [a, b], (320, 240), 0)  # contact 2 px
    large = FrameDetections(0, 0.0, [a, b], (640, 480), 0)  # contact 4 px
    assert join_parts(small, PartRules())[1] == 0 and join_parts(large, PartRules())[1] == 1


def test_the_authors_preset_joins_nothing():
    assert part_rules("authors") is None and part_rules("paper") == PartRules() == part_rules("fast")
