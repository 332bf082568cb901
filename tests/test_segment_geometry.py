"""Grid -> image resampling, GrabCut refinement, connected components and lifting masks to 3-D."""

import numpy as np
import pytest

from loss_slam_cli.segment.instances import components, erode, grabcut_init, grabcut_refine, split_components
from loss_slam_cli.segment.lift import bearing_through, lift_mask
from loss_slam_cli.segment.resample import grid_to_image, resize_nearest


def test_grid_to_image_follows_patch_centres():
    # stride 4, patch 8: patch i covers [4i, 4i + 8), centre 4i + 4
    grid = np.arange(5)[:, None] * np.ones((1, 3), int)  # 5 x 3 grid: row id
    img = grid_to_image(grid, (24, 16), patch_size=8, stride=4)
    rows = img[:, 0]
    # pixel y (centre y + 0.5) takes the patch whose centre 4i + 4 is nearest
    expected = [int(np.clip(np.floor((y + 0.5 - 4) / 4 + 0.5), 0, 4)) for y in range(24)]
    assert rows.tolist() == expected
    assert rows[:6].tolist() == [0, 0, 0, 0, 0, 0] and rows[6] == 1  # 6.5 is nearer 8 than 4
    assert rows[-1] == 4  # beyond the last patch: the last one


def test_grid_to_image_with_stride_equal_to_patch_is_plain_block_upsampling():
    grid = np.array([[1, 2], [3, 4]])
    img = grid_to_image(grid, (16, 16), patch_size=8, stride=8)
    np.testing.assert_array_equal(img, np.kron(grid, np.ones((8, 8), int)))


def test_resize_nearest_keeps_a_mask_in_place():
    mask = np.zeros((100, 200), bool)
    mask[20:40, 50:90] = True
    up = resize_nearest(mask, (200, 400))
    ys, xs = np.nonzero(up)
    assert (ys.min(), ys.max(), xs.min(), xs.max()) == (40, 79, 100, 179)
    np.testing.assert_array_equal(resize_nearest(up, (100, 200)), mask)


def test_erosion_and_grabcut_initialisation():
    import cv2

    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:30] = True
    assert erode(mask, 7).sum() == 14 * 14
    init = grabcut_init(mask, 7)
    assert (init == cv2.GC_FGD).sum() == 14 * 14
    assert init[20, 20] == cv2.GC_FGD and init[0, 0] == cv2.GC_BGD
    assert init[10, 10] == cv2.GC_PR_FGD and init[8, 20] == cv2.GC_PR_FGD  # the band either side of the edge


def test_grabcut_snaps_a_sloppy_mask_to_the_object():
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(120, 8, (120, 160, 3)), 0, 255).astype(np.uint8)
    img[30:90, 40:120] = np.clip(rng.normal((200, 40, 40), 8, (60, 80, 3)), 0, 255).astype(np.uint8)
    truth = np.zeros((120, 160), bool)
    truth[30:90, 40:120] = True
    sloppy = np.zeros_like(truth)
    sloppy[28:92, 37:118] = True  # 2-3 px off on every side (the erosion tolerates 3), as a stride-4 grid gives
    refined = grabcut_refine(img, sloppy, 7, 5, seed=0)
    assert (refined != truth).sum() < 0.01 * truth.sum()
    assert (grabcut_refine(img, sloppy, 7, 5, seed=0) == refined).all()  # seeded
    roi = grabcut_refine(img, sloppy, 7, 5, seed=0, roi_margin=12)
    assert (roi != truth).sum() < 0.01 * truth.sum()


def test_grabcut_without_background_seeds_returns_the_initialisation():
    img = np.zeros((50, 50, 3), np.uint8)
    everything = np.ones((50, 50), bool)
    assert grabcut_refine(img, everything, 7, 5, seed=0).all()
    assert not grabcut_refine(img, np.zeros((50, 50), bool), 7, 5, seed=0).any()


def test_components_are_4_connected_and_filtered():
    mask = np.zeros((100, 100), bool)
    mask[10:50, 10:50] = True  # 1600 px, kept
    mask[50:90, 50:90] = True  # touches the first one only at a corner: a separate 4-component
    mask[60:70, 10:20] = True  # 100 px: too small
    mask[0:40, 70:100] = True  # on the border
    kept, counts = split_components(mask, cluster=3, min_area=1000, drop_border=True)
    assert [(k.bbox, k.area, k.cluster) for k in kept] == [((10, 10, 50, 50), 1600, 3), ((50, 50, 90, 90), 1600, 3)]
    assert (counts.kept, counts.dropped_small, counts.dropped_border) == (2, 1, 1)
    kept, counts = split_components(mask, cluster=3, min_area=1000, drop_border=False)
    assert counts.kept == 3



def test_components_on_the_box_are_the_whole_images():
    import cv2

    rng = np.random.default_rng(5)
    for shape, box in (((120, 90), (slice(17, 80), slice(5, 61))), ((60, 70), (slice(0, 60), slice(0, 70)))):
        mask = np.zeros(shape, bool)
        mask[box] = rng.random(mask[box].shape) < 0.55  # many components of all shapes, some on the border
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4)
        got = components(mask)
        assert len(got) == n - 1 > 10
        for comp, (m, area, (x0, y0, x1, y1)) in enumerate(got, start=1):
            x, y, w, h, a = stats[comp]
            assert np.array_equal(m, labels == comp) and area == a and (x0, y0, x1, y1) == (x, y, x + w, y + h)
    assert components(np.zeros((5, 5), bool)) == []


K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def test_bearing_is_the_unit_ray_through_the_pixel():
    b = bearing_through(K, 319.5, 239.5)
    np.testing.assert_allclose(b, [0, 0, 1])
    b = bearing_through(K, 819.5, 239.5)  # 500 px right = 45 degrees
    np.testing.assert_allclose(b, [np.sqrt(0.5), 0, np.sqrt(0.5)])


def test_lift_uses_the_median_depth_of_the_eroded_mask():
    depth = np.full((480, 640), 4.0, np.float32)
    mask = np.zeros((480, 640), bool)
    mask[100:200, 400:500] = True
    depth[100:200, 400:500] = 2.0
    depth[100:103, 400:500] = 9.0  # a bad edge row: eroded away
    depth[150:160, 450:460] = np.nan  # holes are skipped
    depth[120, 420] = 50.0  # an outlier: the median ignores it
    lifted = lift_mask(mask, depth, K, (480, 640), erosion_kernel=7)
    assert lifted.depth == pytest.approx(2.0) and lifted.depth_spread == pytest.approx(0.0)
    assert lifted.pixel == pytest.approx((449.5, 149.5))
    assert lifted.bbox == (400, 100, 500, 200) and lifted.area == 10000
    expected = np.array([(449.5 - 319.5) / 500 * 2.0, (149.5 - 239.5) / 500 * 2.0, 2.0])
    np.testing.assert_allclose(lifted.point, expected, atol=1e-9)
    assert lifted.range == pytest.approx(np.linalg.norm(expected))


def test_lift_maps_a_load_size_mask_to_image_and_depth_resolution():
    depth_half = np.full((240, 320), 3.0, np.float32)  # depth at half resolution, same field of view
    mask_load = np.zeros((350, 467), bool)
    mask_load[100:200, 200:300] = True
    lifted = lift_mask(mask_load, depth_half, K, (480, 640), erosion_kernel=7)
    assert lifted.depth == pytest.approx(3.0)
    x0, y0, x1, y1 = lifted.bbox
    assert abs(x0 - 200 * 640 / 467) <= 1 and abs(y1 - 200 * 480 / 350) <= 1


def test_lift_without_valid_depth_is_none():
    mask = np.zeros((48, 64), bool)
    mask[10:30, 10:30] = True
    depth = np.full((48, 64), np.nan, np.float32)
    assert lift_mask(mask, depth, K, (48, 64), 7) is None
    depth[:] = 0.0  # zero is "no reading" too
    assert lift_mask(mask, depth, K, (48, 64), 7) is None


def test_a_thin_mask_uses_all_its_pixels_for_depth():
    mask = np.zeros((48, 64), bool)
    mask[20:23, 5:60] = True  # 3 px tall: a 7x7 erosion removes it
    depth = np.full((48, 64), 1.25, np.float32)
    assert lift_mask(mask, depth, K, (48, 64), 7).depth == pytest.approx(1.25)


def test_lift_mask_on_the_object_window_equals_the_whole_image_computation():
    """lift_mask works on the mask's box only; the answer is that of resampling the whole mask."""
    from loss_slam_cli.segment.lift import robust_depth
    from loss_slam_cli.segment.resample import resize_nearest

    rng = np.random.default_rng(3)
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    for t in range(40):
        mask = np.zeros((350, 467), bool)
        y, x = rng.integers(0, 340), rng.integers(0, 460)
        h, w = rng.integers(1, 120, size=2)
        mask[y:y + h, x:x + w] = True
        mask[rng.random(mask.shape) < 0.0005] = True
        depth_shape = (480, 640) if t % 2 else (240, 320)
        depth = rng.uniform(0.5, 5, depth_shape).astype(np.float32)
        depth[rng.random(depth_shape) < 0.3] = np.nan
        got = lift_mask(mask, depth, K, (480, 640), 7)
        ys, xs = np.nonzero(resize_nearest(mask, (480, 640)))
        core = erode(mask, 7)
        stats = robust_depth(depth, resize_nearest(core if core.any() else mask, depth_shape))
        assert got is not None and stats is not None
        assert got.pixel == (float(xs.mean()), float(ys.mean())) and got.area == xs.size
        assert got.bbox == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert (got.depth, got.depth_spread) == stats


@pytest.mark.parametrize("kernel", [3, 7, 8])
def test_region_seeds_are_the_whole_image_seeds_there(kernel):
    # GrabCut on a region takes its seeds from the region grown by the kernel: they must be the whole
    # image's, also where "unsure" pixels (other salient clusters) lie just outside the region
    from loss_slam_cli.segment.instances import _region_init

    rng = np.random.default_rng(kernel)
    mask = np.zeros((80, 100), bool)
    mask[20:50, 30:60] = True
    mask[22:26, 58:64] = True
    unsure = rng.random((80, 100)) < 0.3
    for region in ((10, 60, 20, 70), (0, 80, 0, 100), (18, 52, 28, 62), (0, 30, 50, 100)):
        y0, y1, x0, x1 = region
        whole = grabcut_init(mask, kernel, unsure)[y0:y1, x0:x1]
        np.testing.assert_array_equal(_region_init(mask, unsure, kernel, region), whole)
        np.testing.assert_array_equal(_region_init(mask, None, kernel, region), grabcut_init(mask, kernel)[y0:y1, x0:x1])


@pytest.mark.parametrize("kernel", [1, 3, 7, 8])
def test_seeds_touch_border_is_the_whole_image_erosion_on_the_border(kernel):
    # seeds_touch_border erodes the candidate's box grown by the kernel only: the same answer as eroding
    # the whole image and looking at its border rows and columns
    from loss_slam_cli.segment.instances import seeds_touch_border

    rng = np.random.default_rng(kernel)
    for _ in range(60):
        mask = np.zeros((40, 50), bool)
        y0, x0 = rng.integers(0, 35), rng.integers(0, 45)
        mask[y0:y0 + rng.integers(1, 20), x0:x0 + rng.integers(1, 20)] = True
        mask &= rng.random(mask.shape) < 0.97  # holes: erosion stops there
        for component, _, box in components(mask):
            core = erode(component, kernel)
            want = bool(core[0].any() or core[-1].any() or core[:, 0].any() or core[:, -1].any())
            assert seeds_touch_border(component, box, kernel) == want


def test_a_candidate_with_seeds_on_the_border_runs_at_its_own_working_size():
    # border_max_pixels: a candidate whose eroded mask reaches the border is refined at that working size
    # (its component is dropped on the border anyway); the one inside as without the rule
    from loss_slam_cli.segment.instances import refine_clusters

    rng = np.random.default_rng(3)
    img = rng.integers(90, 110, (120, 160, 3)).astype(np.uint8)
    img[30:70, 40:90] = (200, 40, 40)
    img[0:50, 120:160] = (40, 60, 210)
    mask = np.zeros((120, 160), bool)
    mask[26:74, 36:94] = True  # sloppy, inside
    mask[0:54, 116:160] = True  # sloppy, on the border
    border, inside = (c for c, _, _ in components(mask))  # raster order: the border one starts on row 0
    args = (img, [mask], 7, 3, 0, 12, 0, 10, [None])
    got = refine_clusters(*args, threads=2, border_max_pixels=400)[0]
    np.testing.assert_array_equal(got[:, :110], grabcut_refine(img, inside, 7, 3, 0, 12, 0)[:, :110])
    coarse = grabcut_refine(img, border, 7, 3, 0, 12, 400)
    np.testing.assert_array_equal(got[:, 110:], coarse[:, 110:])
    assert not np.array_equal(coarse, grabcut_refine(img, border, 7, 3, 0, 12, 0))  # another working size
    np.testing.assert_array_equal(refine_clusters(*args, threads=1, border_max_pixels=400)[0], got)
