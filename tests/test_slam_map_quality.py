"""Map completeness against ground-truth object ids: mapped objects, duplicates, spurious landmarks, merges."""

from loss_slam_cli.slam.da_quality import map_completeness


def test_map_completeness_counts_what_the_map_holds():
    # objects 1..4 detected; landmark 0 = object 1, 1 = object 1 again (duplicate), 2 = object 2, 3 = clutter,
    # 4 = object 3 but discarded, 5 holds object 4's detections but mostly object 2's (object 4 absorbed)
    assignments = [(0, 1)] * 5 + [(1, 1)] * 3 + [(2, 2)] * 4 + [(3, None)] * 3 + [(4, 3)] + [(5, 2)] * 3 + [(5, 4)] * 2
    status = ["confirmed", "confirmed", "confirmed", "confirmed", "discarded", "confirmed"]
    merges = [{"gt_object_kept": 1, "gt_object_merged": 1}, {"gt_object_kept": 2, "gt_object_merged": 4}]
    m = map_completeness(assignments, status, merges)
    assert m["objects_detected"] == 4 and m["objects_mapped"] == 2 and m["objects_mapped_fraction"] == 0.5
    assert m["map_landmarks"] == 5 and m["landmarks_per_object"] == 2.0 and m["duplicate_landmarks_per_object"] == 1.0
    assert m["spurious_landmarks"] == 1 and m["spurious_fraction"] == 0.2
    assert m["objects_absorbed"] == 1
    assert m["discarded_landmarks"] == {"of_objects": 1, "of_nothing": 0}
    assert m["merges"] == {"total": 2, "correct": 1, "wrong": 1}


def test_no_ground_truth_no_completeness():
    assert map_completeness([(0, None), (1, None)], ["confirmed", "confirmed"]) is None
