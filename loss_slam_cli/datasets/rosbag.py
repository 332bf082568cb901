"""ROS1 `.bag` files and ROS2 bag folders (sqlite3 or mcap storage), read with rosbags' AnyReader.

Types come from the definitions the bag embeds (always in ROS1, in newer ROS2 bags); otherwise
from the typestore of the bag's `ros_distro` (ROS2_HUMBLE when it records none, `--typestore` to
choose).
"""

from __future__ import annotations

from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.message_source import MessageSource, TopicInfo, exception_text
from loss_slam_cli.datasets.ros_messages import normalize_msgtype
from loss_slam_cli.datasets.ros_sequence import RosSequence
from loss_slam_cli.errors import InputError, UsageError

DEFAULT_ROS2_STORE = "ROS2_HUMBLE"


def _typestore(name: str) -> Any:
    from rosbags.typesys import Stores, get_typestore

    key = name.upper()
    if not key.startswith("ROS"):
        key = f"ROS2_{key}"
    try:
        return get_typestore(Stores[key])
    except KeyError:
        known = ", ".join(s.name for s in Stores if s.name.startswith("ROS"))
        raise UsageError(f"--typestore {name}: unknown typestore (known: {known})") from None


def _storage(path: Path) -> str:
    """'sqlite3' or 'mcap', from the files a ROS2 bag folder holds."""
    if any(path.glob("*.mcap")) or any(path.glob("*.mcap.zstd")):
        return "mcap"
    return "sqlite3"


class RosbagSource(MessageSource):
    def __init__(self, path: Path, typestore: str = ""):
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.interfaces import MessageDefinitionFormat

        self.path = Path(path)
        is_ros2 = self.path.is_dir()
        self.format = f"rosbag2-{_storage(self.path)}" if is_ros2 else "rosbag1"
        store = _typestore(typestore or ("ROS1_NOETIC" if not is_ros2 else DEFAULT_ROS2_STORE))
        try:
            reader = AnyReader([self.path], default_typestore=store)
            reader.open()
            embedded = any(c.msgdef.format != MessageDefinitionFormat.NONE for c in reader.connections)
            distro = reader.readers[0].ros_distro if is_ros2 and not embedded else None
            if not typestore and distro and distro.upper() != DEFAULT_ROS2_STORE[5:]:
                try:
                    distro_store = _typestore(distro)
                except UsageError:
                    distro_store = None  # e.g. 'rosbags': keep the default
                if distro_store is not None:
                    reader.close()
                    reader = AnyReader([self.path], default_typestore=distro_store)
                    reader.open()
        except (AnyReaderError, FileNotFoundError, OSError, KeyError, ValueError, AssertionError) as exc:
            raise InputError(self.path, f"cannot open the bag ({exception_text(exc)})") from None
        except Exception as exc:  # storage back ends raise their own errors (apsw, zstd, ...)
            raise InputError(self.path, f"cannot open the bag ({type(exc).__name__}: {exception_text(exc)})") from None
        self._reader = reader
        self._connections = {name: info.connections for name, info in reader.topics.items()}
        self.topics = {}
        for name, info in reader.topics.items():
            conn = info.connections[0]
            serialization = "ros1" if not is_ros2 else getattr(conn.ext, "serialization_format", "cdr")
            msgtype = normalize_msgtype(info.msgtype or conn.msgtype)
            self.topics[name] = TopicInfo(name, msgtype, info.msgcount, serialization)

    def raw_messages(
        self, topics: Collection[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes | memoryview]]:
        connections = [c for t in topics for c in self._connections[t]]
        try:
            for connection, log_ns, raw in self._reader.messages(connections, start=start_ns, stop=stop_ns):
                yield connection.topic, log_ns, raw
        except GeneratorExit:
            raise
        except Exception as exc:
            raise InputError(
                self.path, f"cannot read {', '.join(topics)} ({type(exc).__name__}: {exception_text(exc)}); truncated or corrupt bag?"
            ) from None

    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        try:
            return self._reader.deserialize(raw, self._connections[topic][0].msgtype)
        except Exception as exc:
            raise self.error(topic, f"cannot decode a {self.topics[topic].msgtype} message ({exception_text(exc)})") from None

    def close(self) -> None:
        if self._reader is not None and self._reader.stack is not None:
            self._reader.close()


def open_rosbag(path: Path, cfg: DatasetConfig | None = None) -> RosSequence:
    cfg = cfg or DatasetConfig()
    return RosSequence(RosbagSource(path, cfg.typestore), cfg)
