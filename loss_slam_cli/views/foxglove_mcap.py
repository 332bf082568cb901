"""RUN/map.mcap for Foxglove (optional extra `foxglove`), written by foxglove-sdk with Foxglove's published
schemas (protobuf `foxglove.*`), so it opens in Foxglove as is.

Topics (log time = the keyframe's stamp):
    /tf                  FrameTransforms   world -> camera (the estimated pose), one per keyframe
    /paths/estimate      PosesInFrame      the path so far, in `world` (also /paths/odometry, /paths/groundtruth)
    /landmarks           SceneUpdate       landmarks seen so far: 95 % ellipsoids, id labels, association lines;
                                           entity "mixtures": a line per max-mixture / EM component, its weight as
                                           thickness, opacity, a text and the entity's metadata
    /objects             SceneUpdate       the sim's ground-truth objects (once)
    /camera/image        CompressedImage   the keyframe's image (JPEG), frame `camera`
    /camera/calibration  CameraCalibration its intrinsics
    /camera/annotations  ImageAnnotations  detection boxes, labelled with their landmark
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from loss_slam_cli.errors import UsageError
from loss_slam_cli.views.run_folder import RunFolder
from loss_slam_cli.views.scene import Scene, SceneKeyframe, build_scene, detection_label, ellipsoid_axes


WORLD, CAMERA = "world", "camera"
MAX_PATH_UPDATES = 500
PATH_TOPICS = {"estimate": "/paths/estimate", "odometry": "/paths/odometry", "groundtruth": "/paths/groundtruth"}


def _foxglove():
    try:
        import foxglove
        from foxglove import channels, messages
    except ImportError:
        raise UsageError("map.mcap needs foxglove-sdk: pip install 'loss-slam-cli[foxglove]'") from None
    return foxglove, channels, messages


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _quaternion(m, R: np.ndarray):
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return m.Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _pose(m, T: np.ndarray):
    return m.Pose(position=m.Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])), orientation=_quaternion(m, T[:3, :3]))


def _stamp(m, t: float):
    ns = _ns(t)
    return m.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


class _Writer:
    def __init__(self, scene: Scene, context):
        _, channels, self.m = _foxglove()
        self.scene = scene
        self.tf = channels.FrameTransformsChannel("/tf", context=context)
        self.paths = {
            name: channels.PosesInFrameChannel(topic, context=context)
            for name, topic in PATH_TOPICS.items()
            if self._path(name) is not None
        }
        self.landmarks = channels.SceneUpdateChannel("/landmarks", context=context)
        self.objects = channels.SceneUpdateChannel("/objects", context=context) if scene.objects else None
        has_images = any(kf.jpeg is not None for kf in scene.keyframes)
        self.image = channels.CompressedImageChannel("/camera/image", context=context) if has_images else None
        self.calibration = (
            channels.CameraCalibrationChannel("/camera/calibration", context=context)
            if has_images and scene.K is not None
            else None
        )
        self.annotations = channels.ImageAnnotationsChannel("/camera/annotations", context=context)
        self.every = max(1, -(-len(scene.keyframes) // MAX_PATH_UPDATES))

    def _path(self, name: str):
        return {"estimate": self.scene.trajectory, "odometry": self.scene.odometry, "groundtruth": self.scene.groundtruth}[name]

    def write(self) -> None:
        seen: set[int] = set()
        for kf in self.scene.keyframes:
            log_time = _ns(kf.timestamp)
            if self.objects is not None and kf.number == 0:
                self.objects.log(self._objects(kf.timestamp), log_time=log_time)
            self._camera(kf, log_time)
            if kf.number % self.every == 0 or kf.number == len(self.scene.keyframes) - 1:
                self._paths(kf.timestamp, log_time)
            seen |= {lm.id for lm in self.scene.landmarks if kf.frame_index in lm.frames}
            self.landmarks.log(self._landmarks(kf, seen), log_time=log_time)

    def _camera(self, kf: SceneKeyframe, log_time: int) -> None:
        m, T = self.m, kf.pose
        transform = m.FrameTransform(
            timestamp=_stamp(m, kf.timestamp),
            parent_frame_id=WORLD,
            child_frame_id=CAMERA,
            translation=m.Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            rotation=_quaternion(m, T[:3, :3]),
        )
        self.tf.log(m.FrameTransforms(transforms=[transform]), log_time=log_time)
        if self.image is not None and kf.jpeg is not None:
            self.image.log(
                m.CompressedImage(timestamp=_stamp(m, kf.timestamp), frame_id=CAMERA, data=kf.jpeg, format="jpeg"),
                log_time=log_time,
            )
            if self.calibration is not None and kf.image_size is not None:
                K = self.scene.K
                P = np.hstack([K, np.zeros((3, 1))])
                self.calibration.log(
                    m.CameraCalibration(
                        timestamp=_stamp(m, kf.timestamp), frame_id=CAMERA, width=kf.image_size[0], height=kf.image_size[1],
                        distortion_model="plumb_bob", D=[0.0] * 5, K=K.reshape(-1).tolist(), R=np.eye(3).reshape(-1).tolist(),
                        P=P.reshape(-1).tolist(),
                    ),
                    log_time=log_time,
                )
        self.annotations.log(self._annotations(kf), log_time=log_time)

    def _annotations(self, kf: SceneKeyframe):
        m = self.m
        stamp = _stamp(m, kf.timestamp)
        colour = m.Color(r=1.0, g=0.2, b=0.2, a=1.0)
        points, texts = [], []
        for d in kf.detections:
            x0, y0, x1, y1 = d.bbox
            corners = [m.Point2(x=float(x), y=float(y)) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
            points.append(m.PointsAnnotation(timestamp=stamp, type=m.PointsAnnotationType.LineLoop, points=corners, outline_color=colour, thickness=2.0))
            label = detection_label(d)
            texts.append(
                m.TextAnnotation(
                    timestamp=stamp, position=m.Point2(x=float(x0), y=float(max(y0 - 2, 0))), text=label, font_size=12.0,
                    text_color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), background_color=m.Color(r=0.0, g=0.0, b=0.0, a=0.6),
                )
            )
        return m.ImageAnnotations(points=points, texts=texts)

    def _paths(self, t: float, log_time: int) -> None:
        m = self.m
        for name, channel in self.paths.items():
            traj = self._path(name)
            poses = traj.poses()[traj.timestamps <= t + 1e-9]
            channel.log(
                m.PosesInFrame(timestamp=_stamp(m, t), frame_id=WORLD, poses=[_pose(m, T) for T in poses]), log_time=log_time
            )

    def _landmarks(self, kf: SceneKeyframe, seen: set[int]):
        m = self.m
        stamp = _stamp(m, kf.timestamp)
        entities = []
        red = m.Color(r=0.85, g=0.15, b=0.15, a=0.45)
        for lm in self.scene.landmarks:
            if lm.id not in seen:
                continue
            half, axes = ellipsoid_axes(lm.covariance)
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = axes, lm.position
            sphere = m.SpherePrimitive(pose=_pose(m, T), size=m.Vector3(x=float(2 * half[0]), y=float(2 * half[1]), z=float(2 * half[2])), color=red)
            label = np.eye(4)
            label[:3, 3] = lm.position + np.array([0.0, 0.0, 0.12])
            text = m.TextPrimitive(pose=_pose(m, label), billboard=True, font_size=14.0, scale_invariant=True, color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0), text=f"L{lm.id}")
            entities.append(m.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"landmark/{lm.id}", spheres=[sphere], texts=[text]))
        by_id = {lm.id: lm for lm in self.scene.landmarks}
        points = []
        for d in kf.detections:
            if d.landmark in by_id:
                points += [d.world_point, by_id[d.landmark].position]
        line = m.LinePrimitive(
            type=m.LinePrimitiveLineType.LineList, pose=_pose(m, np.eye(4)), thickness=0.01, scale_invariant=False,
            points=[m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points], color=m.Color(r=1.0, g=0.8, b=0.0, a=1.0),
        )
        entities.append(m.SceneEntity(timestamp=stamp, frame_id=WORLD, id="associations", lines=[line]))
        entities.append(self._mixtures(kf, by_id, stamp))
        return m.SceneUpdate(entities=entities)

    def _mixtures(self, kf: SceneKeyframe, by_id: dict, stamp):
        """One line per max-mixture / EM component (the winner orange, the others blue, fainter and thinner as
        their weight falls), a weight label at its middle, and `det i -> Lj` = weight in the metadata."""
        m = self.m
        lines, texts, metadata = [], [], []
        for d in kf.detections:
            for j, w in d.components if len(d.components) > 1 else ():
                if j not in by_id:
                    continue
                a, b = d.world_point, by_id[j].position
                colour = m.Color(r=1.0, g=0.5, b=0.05, a=1.0) if j == d.winner else m.Color(r=0.1, g=0.45, b=0.7, a=0.25 + 0.75 * w)
                lines.append(m.LinePrimitive(
                    type=m.LinePrimitiveLineType.LineStrip, pose=_pose(m, np.eye(4)), thickness=0.003 + 0.02 * w, scale_invariant=False,
                    points=[m.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in (a, b)], color=colour,
                ))
                middle = np.eye(4)
                middle[:3, 3] = (a + b) / 2
                texts.append(m.TextPrimitive(pose=_pose(m, middle), billboard=True, font_size=11.0, scale_invariant=True,
                                             color=colour, text=f"{w:.2f}"))
                metadata.append(m.KeyValuePair(key=f"det {d.index} -> L{j}", value=f"{w:.6g}"))
        return m.SceneEntity(timestamp=stamp, frame_id=WORLD, id="mixtures", lines=lines, texts=texts, metadata=metadata)

    def _objects(self, t: float):
        m = self.m
        stamp = _stamp(m, t)
        grey = m.Color(r=0.6, g=0.6, b=0.6, a=0.5)
        entities = []
        for obj, pose in self.scene.objects:
            size = m.Vector3(x=float(obj.size[0]), y=float(obj.size[1]), z=float(obj.size[2]))
            shape = {"cylinders": [m.CylinderPrimitive(pose=_pose(m, pose), size=size, bottom_scale=1.0, top_scale=1.0, color=grey)]}
            if obj.shape != "cylinder":
                shape = {"cubes": [m.CubePrimitive(pose=_pose(m, pose), size=size, color=grey)]}
            label = pose.copy()
            label[2, 3] += obj.size[2] / 2 + 0.1
            text = m.TextPrimitive(pose=_pose(m, label), billboard=True, font_size=12.0, scale_invariant=True, color=m.Color(r=0.9, g=0.9, b=0.9, a=1.0), text=f"object {obj.id}")
            entities.append(m.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"object/{obj.id}", texts=[text], **shape))
        return m.SceneUpdate(entities=entities)


def write_map_mcap(run_dir: Path, out: Path | None = None, *, images: bool = True) -> Path:
    """Write RUN/map.mcap (or `out`) from the run folder; returns its path. Written beside, then renamed."""
    foxglove, _, _ = _foxglove()
    run = RunFolder(Path(run_dir))
    target = Path(out) if out is not None else run.layout.map_mcap
    scene = build_scene(run, images=images)
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.name}.partial")
    partial.unlink(missing_ok=True)
    context = foxglove.Context()
    try:
        with foxglove.open_mcap(partial, context=context):
            _Writer(scene, context).write()
        partial.replace(target)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return target
