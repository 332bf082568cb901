"""ROS messages <-> numpy, for every bag and MCAP reader and writer.

Decoding works on any attribute-style message object (rosbags dataclasses, mcap_ros2 dynamic
messages, ROS1 or ROS2 field names). Encoding produces plain nested dicts with ROS2 field names,
which mcap_ros2 serialises as they are and the rosbags writers turn into typestore messages.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from typing import Any

import numpy as np

from loss_slam_cli.datasets.depth_units import MM_PER_METRE, depth_from_units, depth_to_units
from loss_slam_cli.transforms import poses_to_tq

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
POSE_TYPES = (ODOMETRY, POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, TRANSFORM_STAMPED)
# Types whose first field is std_msgs/Header: their stamp can be read from the raw bytes.
HEADER_FIRST_TYPES = frozenset((*IMAGE_TYPES, CAMERA_INFO, *POSE_TYPES))

COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1,
                   "bayer_rggb8": 1, "bayer_bggr8": 1, "bayer_gbrg8": 1, "bayer_grbg8": 1}
# OpenCV names a Bayer pattern by the second row's first two pixels: ROS's RGGB is OpenCV's BG
BAYER_TO_RGB = {"bayer_rggb8": "COLOR_BayerBG2RGB", "bayer_bggr8": "COLOR_BayerRG2RGB",
                "bayer_gbrg8": "COLOR_BayerGR2RGB", "bayer_grbg8": "COLOR_BayerGB2RGB"}
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "equidistant")
DEPTH_ENCODINGS = {"16UC1": 2, "32FC1": 4}


class MessageError(ValueError):
    """A message that cannot be turned into what it should hold; callers add file and topic."""


def normalize_msgtype(name: str) -> str:
    """'sensor_msgs/Image' (ROS1, ros1msg schemas) -> 'sensor_msgs/msg/Image'."""
    parts = name.strip("/").split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


def stamp_seconds(sec: int, nanosec: int) -> float:
    return float(sec) + float(nanosec) * 1e-9


def nanoseconds_to_seconds(ns: int) -> float:
    """Float seconds of an integer nanosecond time, without the rounding of ns / 1e9 at epoch scale."""
    return stamp_seconds(ns // 1_000_000_000, ns % 1_000_000_000)


def split_stamp(t: float) -> tuple[int, int]:
    """Float seconds -> (sec, nanosec), rounded to the nearest nanosecond."""
    sec = int(np.floor(t))
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return sec, nanosec


def header_stamp(msg: Any) -> float | None:
    """The header stamp in seconds, None when it is zero (unset)."""
    stamp = msg.header.stamp
    sec = int(stamp.sec)
    nanosec = int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))
    if sec == 0 and nanosec == 0:
        return None
    return stamp_seconds(sec, nanosec)


def raw_header_stamp_ns(raw: bytes | memoryview, serialization: str) -> int | None:
    """Header stamp (ns) read straight from a serialised header-first message; None if unset.

    CDR: a 4-byte encapsulation header, then int32 sec, uint32 nanosec. ROS1: uint32 seq, then
    uint32 sec, uint32 nsec. Reading 12 bytes lets a reader index thousands of images without
    decoding their pixels.
    """
    if len(raw) < 12:
        raise MessageError(f"message of {len(raw)} bytes is too short for a header")
    if serialization == "ros1":
        sec, nanosec = struct.unpack_from("<II", raw, 4)
    elif serialization == "cdr":
        kind = bytes(raw[:2])  # plain (X)CDR only: the other encapsulations put more in front
        if kind in (b"\x00\x01", b"\x00\x07"):
            sec, nanosec = struct.unpack_from("<iI", raw, 4)
        elif kind in (b"\x00\x00", b"\x00\x06"):
            sec, nanosec = struct.unpack_from(">iI", raw, 4)
        else:
            raise MessageError(f"not plain CDR data (encapsulation header {bytes(raw[:4]).hex()})")
    else:
        raise MessageError(f"cannot read stamps of '{serialization}' messages")
    if sec == 0 and nanosec == 0:
        return None
    return sec * 1_000_000_000 + nanosec


def _buffer(data: Any) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).reshape(-1)
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, dtype=np.uint8)
    return np.asarray(data, dtype=np.uint8)


def _pixels(msg: Any, channels_bytes: int) -> np.ndarray:
    """(H, W * bytes per pixel) uint8 rows of a sensor_msgs/Image, row padding removed."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    data = _buffer(msg.data)
    if height <= 0 or width <= 0:
        raise MessageError(f"empty image ({width}x{height})")
    row = width * channels_bytes
    if step < row or len(data) < height * step:
        raise MessageError(
            f"image data is {len(data)} bytes with step {step}, expected {height} rows of >= {row} bytes"
        )
    return data[: height * step].reshape(height, step)[:, :row]


def image_encoding(msg: Any, msgtype: str) -> str:
    """The pixel encoding of an Image, or the format string of a CompressedImage."""
    return str(msg.encoding) if msgtype == IMAGE else str(msg.format)


def image_kind(msg: Any, msgtype: str) -> str | None:
    """'rgb', 'depth' or None (an image this project does not read, e.g. mono16 infrared)."""
    if msgtype == COMPRESSED_IMAGE:
        return "depth" if "compresseddepth" in str(msg.format).lower() else "rgb"
    encoding = str(msg.encoding)
    if encoding in COLOR_ENCODINGS:
        return "rgb"
    if encoding in DEPTH_ENCODINGS:
        return "depth"
    return None


def decode_rgb(msg: Any, msgtype: str) -> np.ndarray:
    """HxWx3 uint8 RGB from an Image (rgb8, bgr8, rgba8, bgra8, mono8) or a JPEG/PNG CompressedImage."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        if "compresseddepth" in str(msg.format).lower():
            raise MessageError(f"CompressedImage format '{msg.format}' is depth, not a colour image")
        bgr = cv2.imdecode(_buffer(msg.data), cv2.IMREAD_COLOR)
        if bgr is None:
            raise MessageError(f"cannot decode CompressedImage (format '{msg.format}')")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    encoding = str(msg.encoding)
    if encoding not in COLOR_ENCODINGS:
        raise MessageError(f"colour encoding '{encoding}' is not supported ({', '.join(COLOR_ENCODINGS)})")
    channels = COLOR_ENCODINGS[encoding]
    pixels = _pixels(msg, channels).reshape(int(msg.height), int(msg.width), channels)
    if encoding in BAYER_TO_RGB:
        return cv2.cvtColor(np.ascontiguousarray(pixels[:, :, 0]), getattr(cv2, BAYER_TO_RGB[encoding]))
    if encoding == "mono8":
        return np.repeat(pixels, 3, axis=2)
    if encoding.startswith("bgr"):
        return np.ascontiguousarray(pixels[:, :, 2::-1])
    return np.ascontiguousarray(pixels[:, :, :3])


def _decode_compressed_depth(msg: Any) -> np.ndarray:
    """image_transport's compressedDepth: a 12-byte header (int32 format, float32 quantA, quantB), then a PNG."""
    import cv2

    data = _buffer(msg.data)
    if len(data) <= 12:
        raise MessageError("compressedDepth message has no image data")
    _, quant_a, quant_b = struct.unpack_from("<iff", data.tobytes()[:12])
    png = cv2.imdecode(data[12:], cv2.IMREAD_UNCHANGED)
    if png is None or png.dtype != np.uint16 or png.ndim != 2:
        raise MessageError(f"cannot decode compressedDepth data (format '{msg.format}')")
    if str(msg.format).strip().startswith("32FC1"):
        inverse = png.astype(np.float32)
        depth = np.full(png.shape, np.nan, dtype=np.float32)
        valid = png != 0
        depth[valid] = np.float32(quant_a) / (inverse[valid] - np.float32(quant_b))
        return depth
    return depth_from_units(png, MM_PER_METRE)


def decode_depth(msg: Any, msgtype: str, units_per_metre: float | None = None) -> np.ndarray:
    """HxW float32 metres, NaN invalid: 16UC1 (mm, 0 and 65535 = invalid), 32FC1 (m; NaN, inf and <= 0
    invalid), compressedDepth, or a 16-bit PNG CompressedImage (mm). `units_per_metre` overrides the
    encoding's unit (16UC1 1000, 32FC1 1)."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        if "compresseddepth" in str(msg.format).lower():
            return _decode_compressed_depth(msg)
        png = cv2.imdecode(_buffer(msg.data), cv2.IMREAD_UNCHANGED)
        if png is None or png.dtype != np.uint16 or png.ndim != 2:
            raise MessageError(f"CompressedImage format '{msg.format}' is not 16-bit depth")
        return depth_from_units(png, units_per_metre or MM_PER_METRE)
    encoding = str(msg.encoding)
    if encoding not in DEPTH_ENCODINGS:
        raise MessageError(f"depth encoding '{encoding}' is not supported (16UC1 millimetres, 32FC1 metres)")
    height, width = int(msg.height), int(msg.width)
    order = ">" if int(msg.is_bigendian) else "<"
    pixels = _pixels(msg, DEPTH_ENCODINGS[encoding])
    if encoding == "16UC1":
        mm = np.ascontiguousarray(pixels).view(f"{order}u2").reshape(height, width).astype(np.uint16)
        return depth_from_units(mm, units_per_metre or MM_PER_METRE)
    depth = np.ascontiguousarray(pixels).view(f"{order}f4").reshape(height, width).astype(np.float32)
    if units_per_metre:
        depth /= np.float32(units_per_metre)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


def camera_matrix(msg: Any) -> np.ndarray:
    """3x3 K of a sensor_msgs/CameraInfo (ROS2 `k`, ROS1 `K`)."""
    k = getattr(msg, "k", None)
    if k is None:
        k = getattr(msg, "K")
    K = np.asarray(k, dtype=np.float64).reshape(3, 3)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.all(np.isfinite(K)):
        raise MessageError(f"CameraInfo has no valid K (fx={K[0, 0]}, fy={K[1, 1]})")
    return K


def distortion(msg: Any) -> tuple[str, np.ndarray]:
    """(model, coefficients) of a CameraInfo; coefficients all zero means none. MessageError for a model
    with non-zero coefficients this project cannot undistort."""
    model = str(getattr(msg, "distortion_model", "") or "")
    d = getattr(msg, "d", None)
    if d is None:
        d = getattr(msg, "D", [])
    coeffs = np.asarray(d if d is not None else [], dtype=np.float64).reshape(-1)
    if coeffs.size and not np.all(np.isfinite(coeffs)):
        raise MessageError(f"CameraInfo distortion coefficients are not finite: {coeffs.tolist()}")
    if np.any(coeffs != 0) and model not in DISTORTION_MODELS:
        raise MessageError(
            f"CameraInfo distortion model '{model}' with coefficients {coeffs.tolist()} is not supported "
            f"(undistorted: {', '.join(DISTORTION_MODELS)}); record the rectified images (image_rect) and their CameraInfo"
        )
    if model == "equidistant" and np.any(coeffs != 0) and coeffs.size != 4:
        raise MessageError(f"CameraInfo equidistant distortion needs 4 coefficients, got {coeffs.size}")
    return model, coeffs


def header_frame(msg: Any) -> str:
    """header.frame_id without a leading '/'."""
    return _frame_name(msg.header.frame_id)


def pose_child_frame(msg: Any, msgtype: str) -> str:
    """The frame a pose message moves: child_frame_id of Odometry / TransformStamped, else ''."""
    if msgtype in (ODOMETRY, TRANSFORM_STAMPED):
        return _frame_name(getattr(msg, "child_frame_id", ""))
    return ""


def pose_covariance(msg: Any, msgtype: str) -> list[float] | None:
    """The 6 variances (x y z, rotation about x y z) of an Odometry / PoseWithCovarianceStamped, else None."""
    if msgtype not in (ODOMETRY, POSE_WITH_COVARIANCE_STAMPED):
        return None
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(-1)
    if cov.size != 36 or not np.all(np.isfinite(cov)):
        return None
    return cov.reshape(6, 6).diagonal().tolist()


def _vector(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _quaternion(q: Any) -> list[float]:
    xyzw = [float(q.x), float(q.y), float(q.z), float(q.w)]
    norm = float(np.linalg.norm(xyzw))
    if not np.isfinite(norm) or norm < 1e-9:
        raise MessageError(f"invalid orientation quaternion {xyzw}")
    return [c / norm for c in xyzw]


def decode_pose(msg: Any, msgtype: str) -> tuple[list[float], list[float]]:
    """(translation, quaternion x y z w) of an Odometry, PoseStamped, PoseWithCovarianceStamped or TransformStamped."""
    if msgtype == TRANSFORM_STAMPED:
        return _vector(msg.transform.translation), _quaternion(msg.transform.rotation)
    pose = msg.pose.pose if msgtype in (ODOMETRY, POSE_WITH_COVARIANCE_STAMPED) else msg.pose
    return _vector(pose.position), _quaternion(pose.orientation)


def _frame_name(name: str) -> str:
    return str(name).lstrip("/")


def tf_transforms(msg: Any) -> Iterator[tuple[str, str, Any]]:
    """(parent, child, TransformStamped) of a tf2_msgs/TFMessage; frame names without a leading '/'."""
    for transform in msg.transforms:
        yield _frame_name(transform.header.frame_id), _frame_name(transform.child_frame_id), transform


# --- encoding (writers) ---------------------------------------------------------------------------


def header_fields(t: float, frame_id: str) -> dict[str, Any]:
    sec, nanosec = split_stamp(t)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def image_fields(t: float, frame_id: str, rgb: np.ndarray, encoding: str) -> dict[str, Any]:
    """sensor_msgs/Image from HxWx3 RGB, as rgb8, bgr8 or mono8."""
    import cv2

    if encoding == "rgb8":
        pixels = rgb
    elif encoding == "bgr8":
        pixels = rgb[:, :, ::-1]
    elif encoding == "mono8":
        pixels = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    else:
        raise ValueError(f"cannot write colour images as '{encoding}' (rgb8, bgr8, mono8)")
    pixels = np.ascontiguousarray(pixels, dtype=np.uint8)
    height, width = pixels.shape[:2]
    return {
        "header": header_fields(t, frame_id),
        "height": height,
        "width": width,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": width * COLOR_ENCODINGS[encoding],
        "data": pixels.tobytes(),
    }


def depth_image_fields(t: float, frame_id: str, depth: np.ndarray, encoding: str) -> dict[str, Any]:
    """sensor_msgs/Image from metres: 32FC1 (exact, NaN kept) or 16UC1 (rounded mm, NaN -> 0)."""
    depth = np.asarray(depth, dtype=np.float32)
    height, width = depth.shape
    if encoding == "32FC1":
        data = depth.astype("<f4").tobytes()
    elif encoding == "16UC1":
        data = depth_to_units(depth, MM_PER_METRE).astype("<u2").tobytes()
    else:
        raise ValueError(f"cannot write depth images as '{encoding}' (32FC1, 16UC1)")
    return {
        "header": header_fields(t, frame_id),
        "height": height,
        "width": width,
        "encoding": encoding,
        "is_bigendian": 0,
        "step": width * DEPTH_ENCODINGS[encoding],
        "data": data,
    }


def compressed_image_fields(t: float, frame_id: str, rgb: np.ndarray, codec: str) -> dict[str, Any]:
    """sensor_msgs/CompressedImage (image_transport 'compressed') from RGB: codec 'jpeg' or 'png'."""
    import cv2

    ext = {"jpeg": ".jpg", "png": ".png"}.get(codec)
    if ext is None:
        raise ValueError(f"cannot compress colour images as '{codec}' (jpeg, png)")
    ok, buf = cv2.imencode(ext, np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:
        raise ValueError(f"OpenCV could not encode a {codec} image")
    return {"header": header_fields(t, frame_id), "format": f"rgb8; {codec} compressed bgr8", "data": buf.tobytes()}


def compressed_depth_fields(t: float, frame_id: str, depth: np.ndarray) -> dict[str, Any]:
    """image_transport 'compressedDepth' (16UC1 PNG of millimetres behind a 12-byte header)."""
    import cv2

    ok, buf = cv2.imencode(".png", depth_to_units(depth, MM_PER_METRE))
    if not ok:
        raise ValueError("OpenCV could not encode a depth PNG")
    header = struct.pack("<iff", 0, 0.0, 0.0)
    return {"header": header_fields(t, frame_id), "format": "16UC1; compressedDepth png", "data": header + buf.tobytes()}


def camera_info_fields(t: float, frame_id: str, K: np.ndarray, width: int, height: int) -> dict[str, Any]:
    K = np.asarray(K, dtype=np.float64)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {
        "header": header_fields(t, frame_id),
        "height": int(height),
        "width": int(width),
        "distortion_model": "plumb_bob",
        "d": [0.0] * 5,
        "k": K.reshape(-1).tolist(),
        "r": np.eye(3).reshape(-1).tolist(),
        "p": P.reshape(-1).tolist(),
    }


def _pose_fields(T: np.ndarray) -> dict[str, Any]:
    t, q = poses_to_tq(T)
    return {
        "position": dict(zip("xyz", map(float, t[0]))),
        "orientation": dict(zip("xyzw", map(float, q[0]))),
    }


def odometry_fields(t: float, frame_id: str, child_frame_id: str, T: np.ndarray) -> dict[str, Any]:
    return {
        "header": header_fields(t, frame_id),
        "child_frame_id": child_frame_id,
        "pose": {"pose": _pose_fields(T), "covariance": [0.0] * 36},
        "twist": {"twist": {"linear": {}, "angular": {}}, "covariance": [0.0] * 36},
    }


def pose_stamped_fields(t: float, frame_id: str, T: np.ndarray) -> dict[str, Any]:
    return {"header": header_fields(t, frame_id), "pose": _pose_fields(T)}


def tf_message_fields(t: float, parent: str, child: str, T: np.ndarray) -> dict[str, Any]:
    pose = _pose_fields(T)
    transform = {
        "header": header_fields(t, parent),
        "child_frame_id": child,
        "transform": {"translation": pose["position"], "rotation": pose["orientation"]},
    }
    return {"transforms": [transform]}
