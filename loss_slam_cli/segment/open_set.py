"""One frame of the paper's Algorithm 1: dense features -> open-set object detections.

cluster (faiss k-means, elbow) -> saliency vote -> per salient cluster: mask at load size, erosion +
GrabCut, connected components, filters -> masks grown over several objects and the room between them cut
into their objects (segment/mask_split.py) -> per instance: latent = its cluster's centroid, 3-D point from
depth; instances that are a piece of the floor or a wall are dropped (segment/surface_rules.py); the cut
and the drop in presets `paper` and `fast`. Pure: no files, no global state beyond the seeded RNGs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from loss_slam_cli.config import SegmentConfig
from loss_slam_cli.detections import Detection
from loss_slam_cli.feature_store import FrameFeatures
from loss_slam_cli.errors import InputError
from loss_slam_cli.segment.cluster import Clustering, cluster_descriptors, kmeans_for
from loss_slam_cli.segment.instances import ComponentCounts, Instance, drop_duplicates, refine_clusters, split_components
from loss_slam_cli.segment.lift import lift_mask
from loss_slam_cli.segment.mask_split import SplitCounts, split_mixed
from loss_slam_cli.segment.resample import grid_to_image, resize_rgb
from loss_slam_cli.segment.presets import apply_preset, region_rules
from loss_slam_cli.segment.saliency_vote import cluster_saliency, salient_clusters
from loss_slam_cli.segment.size_rules import size_rules
from loss_slam_cli.segment.surface_rules import fit_surface, is_room_surface, surface_rules


@dataclass
class OpenSetDebug:
    """What happened in one frame, for overlays and the per-frame cache."""

    clustering: Clustering
    image: np.ndarray  # RGB at load size
    label_image: np.ndarray  # cluster id per load-size pixel
    mean_saliency: np.ndarray
    salient: list[int]
    saliency_threshold: float = 0.0
    instances: list[Instance] = field(default_factory=list)  # kept components, in detection order
    lifted: list[bool] = field(default_factory=list)  # per instance: is a detection (valid depth, not room surface)
    counts: ComponentCounts = field(default_factory=ComponentCounts)
    dropped_no_depth: int = 0
    dropped_surface: int = 0  # instances that were a piece of the floor or a wall
    split: SplitCounts = field(default_factory=SplitCounts)  # masks over several objects, cut (mask_split.py)

    def summary(self) -> dict[str, Any]:
        return {
            "k": self.clustering.k,
            "ssd": [round(s, 6) for s in self.clustering.ssd],
            "cluster_saliency": [None if not np.isfinite(m) else round(float(m), 6) for m in self.mean_saliency],
            "salient": self.salient,
            "components_kept": self.counts.kept,
            "dropped_small": self.counts.dropped_small,
            "dropped_border": self.counts.dropped_border,
            "dropped_duplicate": self.counts.dropped_duplicate,
            "dropped_no_depth": self.dropped_no_depth,
            "dropped_surface": self.dropped_surface,
            "split_masks": self.split.masks,
            "split_parts": self.split.parts,
        }


def check_features(features: FrameFeatures) -> None:
    gh, gw = features.grid_shape
    h, w = features.load_shape
    if gh < 1 or gw < 1 or features.stride < 1 or features.patch_size < 1:
        raise InputError(None, f"frame {features.frame_index}: empty descriptor grid {features.grid_shape}")
    if (gh - 1) * features.stride + features.patch_size > h + features.stride or (
        gw - 1
    ) * features.stride + features.patch_size > w + features.stride:
        raise InputError(
            None,
            f"frame {features.frame_index}: a {gh}x{gw} grid (patch {features.patch_size}, stride "
            f"{features.stride}) does not fit the load size {h}x{w}",
        )


def _salient_lut(salient: list[int], k: int) -> np.ndarray:
    """(k,) bool: which cluster ids are salient (indexed by a label image: np.isin's result, ~20x faster)."""
    lut = np.zeros(k, bool)
    lut[salient] = True
    return lut


def segment_frame(
    rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, features: FrameFeatures, cfg: SegmentConfig
) -> tuple[list[Detection], OpenSetDebug]:
    """Open-set detections of one RGB-D frame from its dense features (paper's Algorithm 1).

    rgb: HxWx3 uint8 at source resolution (K's resolution); depth: float metres, NaN invalid, any
    resolution with the same field of view; features: the frame's descriptor grid and saliency.
    Detections are ordered by cluster id, then by component label (raster order)."""
    check_features(features)
    cfg = apply_preset(cfg)  # a configuration with fields left to its preset
    gh, gw = features.grid_shape
    clustering = cluster_descriptors(
        features.descriptors.reshape(gh * gw, -1),
        k_max=cfg.k_max,
        elbow_ratio=cfg.elbow_ratio,
        elbow_pick=cfg.elbow_pick,
        train_every=cfg.train_every,
        train_min=cfg.train_min,
        niter=cfg.niter,
        nredo=cfg.nredo,
        seed=cfg.seed,
        threads=cfg.threads,
        kmeans=kmeans_for(cfg.device),
    )
    grid_labels = clustering.labels.reshape(gh, gw)
    mean_saliency = cluster_saliency(grid_labels, features.saliency, clustering.k)
    salient = salient_clusters(mean_saliency, cfg.saliency_threshold)
    label_image = grid_to_image(grid_labels, features.load_shape, features.patch_size, features.stride)
    image = resize_rgb(rgb, features.load_shape)
    debug = OpenSetDebug(clustering, image, label_image, mean_saliency, salient, cfg.saliency_threshold)

    region = region_rules(cfg.preset)
    rules = size_rules(features.load_shape, cfg.min_area, cfg.erosion_kernel, cfg.grabcut_roi_margin,
                       region.grabcut_max_pixels)
    union = _salient_lut(salient, clustering.k)[label_image] if region.grow_into_salient else None
    candidates: list[Instance] = []
    masks = [label_image == c for c in salient]
    refined_masks = refine_clusters(image, masks, rules.erosion_kernel, cfg.grabcut_iterations, cfg.seed,
                                    rules.roi_margin, rules.grabcut_max_pixels, rules.min_candidate_area,
                                    [None if union is None else union & ~m for m in masks], cfg.threads,
                                    region.border_max_pixels if cfg.drop_border else 0)
    for c, refined in zip(salient, refined_masks):
        instances, counts = split_components(refined, c, rules.min_area, cfg.drop_border)
        debug.counts.add(counts)
        candidates += instances
    surface = surface_rules(cfg.preset)
    if region.mask_split is not None and surface is not None:  # it tells room from objects by the same tolerance
        candidates, debug.split = split_mixed(candidates, depth, K, rgb.shape[:2], rules.min_area, rules.erosion_kernel,
                                              region.mask_split, surface, cfg.seed)
        debug.counts.kept += debug.split.parts - debug.split.masks
        debug.dropped_surface += debug.split.room_only  # a cut mask with nothing left was floor or wall
    if region.duplicate_iou > 0:
        candidates, debug.counts.dropped_duplicate = drop_duplicates(candidates, region.duplicate_iou)
        debug.counts.kept -= debug.counts.dropped_duplicate
    detections: list[Detection] = []
    for inst in candidates:
        lifted = lift_mask(inst.mask, depth, K, rgb.shape[:2], rules.erosion_kernel)
        debug.instances.append(inst)
        if lifted is None:
            debug.lifted.append(False)
            debug.dropped_no_depth += 1
            continue
        if surface is not None and is_room_surface(
            fit_surface(inst.mask, depth, K, rgb.shape[:2], rules.erosion_kernel, surface), surface
        ):
            debug.lifted.append(False)
            debug.dropped_surface += 1
            continue
        debug.lifted.append(True)
        latent = clustering.centroids[inst.cluster].astype(np.float64)
        detections.append(lifted.detection(latent, cluster=inst.cluster, saliency=float(mean_saliency[inst.cluster])))
    return detections, debug
