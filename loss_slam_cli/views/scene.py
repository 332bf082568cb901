"""What the interactive views (rerun, Foxglove) show of a run, gathered once from its folder.

Per keyframe: the estimated camera pose, the keyframe's image (JPEG, from the dataset where it can be
opened), its detections with their box, world point and association. The association is the back end's own
(associations.jsonl: the landmark, or for a max-mixture / EM factor every component with its weight). A run
folder made before slam wrote that file records only which keyframes observed each landmark (landmarks.json
"frames"); there a detection is drawn associated to the nearest landmark that observed its keyframe (each
landmark once per keyframe, nearest pairs first), and `Scene.associations` says "reconstructed".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.views.frames import groundtruth_to_run, transform_points
from loss_slam_cli.views.run_folder import GroundTruthObject, Landmark, RunFolder

RECORDED, RECONSTRUCTED = "recorded", "reconstructed"
RECONSTRUCTED_NOTICE = ("no associations.jsonl (a run made before slam wrote it): each detection is drawn to the nearest "
                        "landmark that observed its keyframe, and mixture weights are not shown")
STAMP_TOLERANCE = 1e-4  # s, a detection frame's stamp vs a keyframe's
CHI2_3D_95 = 7.814727903251178  # 95 % of a 3-D Gaussian: ellipsoid half-axes sqrt(7.81 * eigenvalue)


@dataclass(frozen=True)
class SceneDetection:
    index: int  # within the keyframe
    bbox: tuple[int, int, int, int]  # x0, y0, x1, y1 pixels
    pixel: tuple[float, float]
    world_point: np.ndarray  # (3,) the detection's 3-D point in the run's frame
    landmark: int | None  # the landmark on the map it is drawn associated to
    gt_object_id: int | None = None
    note: str = ""  # why it has no landmark on the map: "new landmark, tentative", "rejected (max_depth)", ...
    components: tuple[tuple[int, float], ...] = ()  # mixture components on the map: (landmark, weight)
    winner: int | None = None  # mixtures: the component the back end ranks first


@dataclass(frozen=True)
class SceneKeyframe:
    number: int  # keyframe number within the run (0..)
    timestamp: float
    frame_index: int | None
    pose: np.ndarray  # 4x4 T_run_cam (estimate)
    detections: list[SceneDetection] = field(default_factory=list)
    jpeg: bytes | None = None
    image_size: tuple[int, int] | None = None  # width, height


@dataclass(frozen=True)
class Scene:
    name: str
    trajectory: Trajectory
    odometry: Trajectory | None
    groundtruth: Trajectory | None  # in the run's frame
    landmarks: list[Landmark]
    objects: list[tuple[GroundTruthObject, np.ndarray]]  # (object, 4x4 pose in the run's frame)
    keyframes: list[SceneKeyframe]
    K: np.ndarray | None  # 3x3 intrinsics of the keyframe images
    gravity_up: np.ndarray | None
    associations: str = RECORDED  # RECORDED (associations.jsonl) | RECONSTRUCTED (an older run folder)

    def first_seen(self, landmark: Landmark) -> float:
        """Stamp of the first keyframe that observed the landmark (the run's first stamp if unknown)."""
        stamps = [k.timestamp for k in self.keyframes if k.frame_index in set(landmark.frames)]
        return min(stamps) if stamps else float(self.trajectory.timestamps[0])


def detection_label(d: SceneDetection) -> str:
    """"det 2 -> L5", "det 2 -> L5 (L5 0.97, L4 0.03)" for a mixture, "det 2: L9 tentative" off the map."""
    if d.landmark is None:
        return f"det {d.index}: {d.note}" if d.note else f"det {d.index}"
    mixture = f" ({', '.join(f'L{j} {w:.2f}' for j, w in d.components)})" if len(d.components) > 1 else ""
    return f"det {d.index} -> L{d.landmark}{mixture}"


def ellipsoid_axes(covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(half sizes (3,), rotation 3x3 with the axes as columns) of the 95 % ellipsoid of a 3x3 covariance."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    return np.sqrt(CHI2_3D_95 * np.clip(values, 0.0, None)), vectors


def associate(points: np.ndarray, landmarks: Sequence[Landmark]) -> list[int | None]:
    """Each point's landmark: nearest pairs first, each landmark used once."""
    out: list[int | None] = [None] * len(points)
    if not len(points) or not landmarks:
        return out
    positions = np.array([lm.position for lm in landmarks])
    distances = np.linalg.norm(points[:, None, :] - positions[None, :, :], axis=2)
    used: set[int] = set()
    for flat in np.argsort(distances, axis=None, kind="stable"):
        i, j = divmod(int(flat), len(landmarks))
        if out[i] is None and j not in used:
            out[i] = landmarks[j].id
            used.add(j)
    return out


def _jpeg(rgb: np.ndarray) -> bytes:
    import cv2

    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return data.tobytes()


def _object_pose(obj: GroundTruthObject, T: np.ndarray) -> np.ndarray:
    from loss_slam_cli.transforms import pose_matrix

    return T @ pose_matrix(obj.center, obj.quaternion_xyzw)


def build_scene(run: RunFolder, images: bool = True) -> Scene:
    trajectory = run.trajectory
    gt = run.groundtruth
    anchor = run.odometry if run.odometry is not None else trajectory
    T = groundtruth_to_run(gt, anchor)
    mapped_gt = Trajectory.from_poses(gt.timestamps, T @ gt.poses()) if T is not None and gt is not None else None
    objects = [(o, _object_pose(o, T)) for o in (run.objects or [])] if T is not None else []
    gravity = T[:3, :3] @ np.array([0.0, 0.0, 1.0]) if T is not None and run.objects is not None else None
    detections = run.detections
    by_stamp = {}
    if detections is not None:
        for frame in detections.frames:
            by_stamp[round(frame.timestamp / STAMP_TOLERANCE)] = frame
    keyframes = []
    poses = trajectory.poses()
    for k, (t, pose) in enumerate(zip(trajectory.timestamps, poses)):
        frame = by_stamp.get(round(t / STAMP_TOLERANCE))
        dets: list[SceneDetection] = []
        if frame is not None and frame.objects:
            dets = _detections(run, frame, pose)
        size = tuple(frame.image_size) if frame is not None and frame.image_size[0] else None
        keyframes.append(SceneKeyframe(k, float(t), None if frame is None else frame.frame_index, pose, dets, None, size))
    K = None
    if detections is not None and "intrinsics" in detections.header:
        fx, fy, cx, cy = detections.header["intrinsics"]
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    if images and run.dataset is not None:
        keyframes, K = _with_images(run, keyframes, K)
    return Scene(run.name, trajectory, run.odometry, mapped_gt, run.landmarks, objects, keyframes, K, gravity,
                 RECONSTRUCTED if run.associations is None else RECORDED)


def _detections(run: RunFolder, frame, pose: np.ndarray) -> list[SceneDetection]:
    points = transform_points(pose, np.array([d.point for d in frame.objects]))
    boxes = [(tuple(int(v) for v in d.bbox), (float(d.pixel[0]), float(d.pixel[1]))) for d in frame.objects]
    recorded = run.associations
    if recorded is None:
        ids = associate(points, [lm for lm in run.landmarks if frame.frame_index in lm.frames])
        return [SceneDetection(i, *boxes[i], points[i], ids[i], d.gt_object_id) for i, d in enumerate(frame.objects)]
    out = []
    for i, d in enumerate(frame.objects):
        a = recorded.get((frame.frame_index, i))
        if a is None:
            out.append(SceneDetection(i, *boxes[i], points[i], None, d.gt_object_id, "not in associations.jsonl"))
            continue
        note = "" if a.on_map else (f"rejected ({a.rejected_by})" if a.decision == "rejected" else f"L{a.landmark} {a.status}")
        components = tuple((j, w) for j, w, on_map in a.components if on_map) if a.on_map else ()
        out.append(SceneDetection(i, *boxes[i], points[i], a.landmark if a.on_map else None, d.gt_object_id, note, components, a.winner))
    return out


def _with_images(run: RunFolder, keyframes: list[SceneKeyframe], K: np.ndarray | None):
    out = []
    with run.open_dataset() as sequence:
        stamps = np.asarray(sequence.timestamps)
        K = np.asarray(sequence.K) if K is None else K
        for kf in keyframes:
            index = kf.frame_index
            if index is None or index >= len(stamps) or abs(stamps[index] - kf.timestamp) > STAMP_TOLERANCE:
                nearest = int(np.argmin(np.abs(stamps - kf.timestamp)))
                index = nearest if abs(stamps[nearest] - kf.timestamp) <= STAMP_TOLERANCE else None
            if index is None:
                out.append(kf)
                continue
            rgb = sequence[index].rgb
            out.append(
                SceneKeyframe(kf.number, kf.timestamp, index, kf.pose, kf.detections, _jpeg(rgb), (rgb.shape[1], rgb.shape[0]))
            )
    return out, K
