"""A run logged to rerun (optional extra `rerun`): `loss-slam view RUN --rrd FILE` / `--spawn`.

Entities (timelines `keyframe` and `time`, seconds):
    world/groundtruth, world/odometry, world/estimate   paths (LineStrips3D) growing over time
    world/camera                                        the estimated camera pose (Transform3D)
    world/camera/image                                  Pinhole + the keyframe's image (EncodedImage, JPEG)
    world/camera/image/detections                       boxes (Boxes2D) labelled with the detection's landmark
    world/landmarks                                     points with ids (those seen so far)
    world/landmarks/ellipsoids                          95 % covariance ellipsoids (Ellipsoids3D)
    world/associations                                  a line from each detection's 3-D point to its landmark
    world/associations/mixtures                         max-mixture / EM detections: one line per component, its
                                                        weight as label, radius and colour (AnyValues: weight, ...)
    world/objects                                       the sim's ground-truth objects (Boxes3D, static)
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.views.run_folder import RunFolder
from loss_slam_cli.views.scene import Scene, SceneKeyframe, build_scene, detection_label, ellipsoid_axes

APPLICATION_ID = "loss-slam"
MAX_PATH_UPDATES = 500  # growing paths are re-logged at most this often (long runs stay small)
NO_LANDMARK = 65535  # class id (uint16) of a detection with no landmark on the map
COLOURS = {"groundtruth": (150, 150, 150), "odometry": (255, 127, 14), "estimate": (31, 119, 180)}


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise UsageError("the rerun view needs rerun-sdk: pip install 'loss-slam-cli[rerun]'") from None
    return rr


def _quaternions(rotations: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rotations).as_quat()  # x y z w


def _static(rec, rr, scene: Scene) -> None:
    if scene.gravity_up is not None and abs(scene.gravity_up[2]) > 0.99:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if scene.objects:
        poses = np.array([pose for _, pose in scene.objects])
        rec.log(
            "world/objects",
            rr.Boxes3D(
                centers=poses[:, :3, 3],
                half_sizes=np.array([o.size / 2 for o, _ in scene.objects]),
                quaternions=[rr.Quaternion(xyzw=q) for q in _quaternions(poses[:, :3, :3])],
                labels=[f"object {o.id}" for o, _ in scene.objects],
                class_ids=[o.id for o, _ in scene.objects],
            ),
            static=True,
        )


def _paths(rec, rr, scene: Scene, t: float, k: int, every: int) -> None:
    if k % every and k != len(scene.keyframes) - 1:
        return
    for name, traj in (("groundtruth", scene.groundtruth), ("odometry", scene.odometry), ("estimate", scene.trajectory)):
        if traj is None:
            continue
        seen = traj.positions[traj.timestamps <= t + 1e-9]
        if len(seen) >= 2:
            rec.log(f"world/{name}", rr.LineStrips3D([seen], colors=[COLOURS[name]], radii=[0.01], labels=[name]))


def _camera(rec, rr, scene: Scene, kf: SceneKeyframe) -> None:
    rec.log("world/camera", rr.Transform3D(translation=kf.pose[:3, 3], mat3x3=kf.pose[:3, :3]))
    if scene.K is not None and kf.image_size is not None:
        w, h = kf.image_size
        rec.log("world/camera/image", rr.Pinhole(image_from_camera=scene.K, width=w, height=h, camera_xyz=rr.ViewCoordinates.RDF))
    if kf.jpeg is not None:
        rec.log("world/camera/image", rr.EncodedImage(contents=kf.jpeg, media_type="image/jpeg"))
    boxes = [d.bbox for d in kf.detections]
    labels = [detection_label(d) for d in kf.detections]
    rec.log(
        "world/camera/image/detections",
        rr.Boxes2D(
            array=np.array(boxes, dtype=np.float64).reshape(-1, 4),
            array_format=rr.Box2DFormat.XYXY,
            labels=labels,
            class_ids=[NO_LANDMARK if d.landmark is None else d.landmark for d in kf.detections],
        ),
    )


def _landmarks(rec, rr, scene: Scene, kf: SceneKeyframe, seen: dict[int, int]) -> None:
    for lm in scene.landmarks:
        if kf.frame_index in lm.frames and lm.id not in seen:
            seen[lm.id] = kf.number
    shown = [lm for lm in scene.landmarks if lm.id in seen]
    positions = np.array([lm.position for lm in shown]).reshape(-1, 3)
    rec.log("world/landmarks", rr.Points3D(positions, labels=[f"L{lm.id}" for lm in shown], class_ids=[lm.id for lm in shown], radii=[0.03]))
    axes = [ellipsoid_axes(lm.covariance) for lm in shown]
    rec.log(
        "world/landmarks/ellipsoids",
        rr.Ellipsoids3D(
            centers=positions,
            half_sizes=np.array([a[0] for a in axes]).reshape(-1, 3),
            quaternions=[rr.Quaternion(xyzw=q) for q in _quaternions(np.array([a[1] for a in axes]).reshape(-1, 3, 3))],
            class_ids=[lm.id for lm in shown],
        ),
    )
    by_id = {lm.id: lm for lm in scene.landmarks}
    lines = [[d.world_point, by_id[d.landmark].position] for d in kf.detections if d.landmark in by_id]
    labels = [f"det {d.index} -> L{d.landmark}" for d in kf.detections if d.landmark in by_id]
    rec.log("world/associations", rr.LineStrips3D(np.array(lines).reshape(-1, 2, 3), labels=labels, radii=[0.005]))
    _mixtures(rec, rr, kf, by_id)


def _mixtures(rec, rr, kf: SceneKeyframe, by_id: dict) -> None:
    """One line per mixture component, thicker and more opaque with its weight; the winner orange, the others blue."""
    parts = [(d, j, w) for d in kf.detections if len(d.components) > 1 for j, w in d.components if j in by_id]
    if not parts:  # none in this keyframe: the last keyframe's lines and weights go
        rec.log("world/associations/mixtures", rr.Clear(recursive=False))
        return
    strips = np.array([[d.world_point, by_id[j].position] for d, j, _ in parts]).reshape(-1, 2, 3)
    colours = [(255, 127, 14, 255) if j == d.winner else (31, 119, 180, int(60 + 195 * w)) for d, j, w in parts]
    rec.log(
        "world/associations/mixtures",
        rr.LineStrips3D(strips, labels=[f"det {d.index} L{j} w={w:.3f}" for d, j, w in parts],
                        radii=[0.002 + 0.01 * w for _, _, w in parts], colors=np.array(colours, dtype=np.uint8).reshape(-1, 4)),
        rr.AnyValues(detection=[d.index for d, _, _ in parts], landmark=[j for _, j, _ in parts], weight=[w for _, _, w in parts]),
    )


def log_scene(rec, scene: Scene) -> None:
    rr = _rerun()
    _static(rec, rr, scene)
    every = max(1, -(-len(scene.keyframes) // MAX_PATH_UPDATES))
    seen: dict[int, int] = {}
    for kf in scene.keyframes:
        rec.set_time("keyframe", sequence=kf.number)
        rec.set_time("time", duration=kf.timestamp - scene.keyframes[0].timestamp)
        _paths(rec, rr, scene, kf.timestamp, kf.number, every)
        _camera(rec, rr, scene, kf)
        _landmarks(rec, rr, scene, kf, seen)


def write_rrd(run_dir: Path, out: Path | None = None, *, spawn: bool = False, images: bool = True) -> Path | None:
    """Log the run to `out` (default RUN/map.rrd); with `spawn`, to a rerun viewer started here instead.

    Returns the .rrd written (None when only spawned)."""
    rr = _rerun()
    run = RunFolder(Path(run_dir))
    scene = build_scene(run, images=images)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{run.path.resolve()}")
    if spawn:
        if shutil.which("rerun") is None:
            raise UsageError("--spawn: no rerun viewer on PATH (pip install rerun-sdk installs one); use --rrd FILE")
        rec.spawn()
        log_scene(rec, scene)
        rec.flush()
        return None
    target = Path(out) if out is not None else run.layout.map_rrd
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.partial")
    rec.save(partial)
    try:
        log_scene(rec, scene)
        rec.flush()
        rec.disconnect()
        partial.replace(target)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    if not target.is_file():
        raise InputError(target, "rerun wrote nothing")
    return target
