"""Plain `.mcap` files, read with `mcap` (chunk indexes for random access) and `mcap_ros2` (CDR).

Channels with `ros2msg` schemas are decoded by mcap_ros2. Channels with `ros1msg` schemas are
decoded as ROS1 from their schema text with rosbags, even when the channel claims `cdr`: the
schema decides, because some writers (e.g. robocodec) label ROS1 payloads as cdr.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

from loss_slam_cli.config import DatasetConfig
from loss_slam_cli.datasets.message_source import MessageSource, TopicInfo, exception_text
from loss_slam_cli.datasets.ros_messages import normalize_msgtype
from loss_slam_cli.datasets.ros_sequence import RosSequence
from loss_slam_cli.errors import InputError

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _serialization(schema: Any, message_encoding: str) -> str:
    if (schema is not None and schema.encoding == "ros1msg") or message_encoding == "ros1":
        return "ros1"
    if message_encoding == "cdr" and (schema is None or schema.encoding == "ros2msg"):
        return "cdr"
    return f"{message_encoding}/{schema.encoding if schema is not None else 'no schema'}"


class McapSource(MessageSource):
    format = "mcap"

    def __init__(self, path: Path):
        from mcap.exceptions import McapError
        from mcap.reader import SeekingReader

        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise InputError(self.path, f"cannot open ({exc.strerror})") from None
        try:
            self._reader = SeekingReader(self._file)
            self._file.seek(-len(MCAP_MAGIC), 2)
            if self._file.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise McapError("the file does not end with the MCAP magic: it was cut short while being written or copied")
            summary = self._reader.get_summary()
        except (McapError, EOFError, ValueError, OSError) as exc:
            self._file.close()
            raise InputError(self.path, f"truncated or corrupt MCAP file ({exception_text(exc)}); `mcap recover` may repair it") from None
        except Exception as exc:  # the record parser raises struct/Unicode errors on garbage
            self._file.close()
            raise InputError(self.path, f"truncated or corrupt MCAP file ({type(exc).__name__}: {exception_text(exc)})") from None
        if summary is None or not summary.channels:
            channels, schemas, counts = self._scan()
        else:
            channels, schemas = summary.channels, summary.schemas
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
        by_topic: dict[str, list[Any]] = {}
        for _, channel in sorted(channels.items()):
            by_topic.setdefault(channel.topic, []).append(channel)
        self._schemas: dict[str, Any] = {}  # a topic's first channel decides its schema
        self.topics = {}
        for topic, chans in by_topic.items():
            schema = schemas.get(chans[0].schema_id)
            self._schemas[topic] = schema
            msgtype = normalize_msgtype(schema.name) if schema is not None else "(no schema)"
            count = sum(counts.get(c.id, 0) for c in chans) if counts else None
            self.topics[topic] = TopicInfo(topic, msgtype, count, _serialization(schema, chans[0].message_encoding))
        self._decoders: dict[str, Callable[[bytes | memoryview], Any]] = {}

    def _scan(self) -> tuple[dict[int, Any], dict[int, Any], dict[int, int]]:
        """Channels, schemas and counts of an MCAP without a summary section (one linear pass)."""
        channels: dict[int, Any] = {}
        schemas: dict[int, Any] = {}
        counts: dict[int, int] = {}
        try:
            for schema, channel, _ in self._reader.iter_messages(log_time_order=False):
                channels[channel.id] = channel
                if schema is not None:
                    schemas[schema.id] = schema
                counts[channel.id] = counts.get(channel.id, 0) + 1
        except Exception as exc:
            raise InputError(self.path, f"truncated or corrupt MCAP file ({type(exc).__name__}: {exception_text(exc)})") from None
        return channels, schemas, counts

    def raw_messages(
        self, topics: Collection[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes | memoryview]]:
        try:
            for _, channel, message in self._reader.iter_messages(topics=list(topics), starting_at=start_ns, ending_before=stop_ns):
                yield channel.topic, message.log_time, message.data
        except GeneratorExit:
            raise
        except Exception as exc:
            raise InputError(
                self.path, f"cannot read {', '.join(topics)} ({type(exc).__name__}: {exception_text(exc)}); truncated or corrupt MCAP?"
            ) from None

    def _decoder(self, topic: str) -> Callable[[bytes | memoryview], Any]:
        decoder = self._decoders.get(topic)
        if decoder is not None:
            return decoder
        info, schema = self.topics[topic], self._schemas[topic]
        if schema is None:
            raise self.error(topic, "the channel has no schema, cannot decode it")
        if info.serialization == "ros1":
            from rosbags.typesys import Stores, get_types_from_msg, get_typestore

            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(schema.data.decode("utf-8"), info.msgtype))

            def decoder(raw: bytes | memoryview) -> Any:
                return store.deserialize_ros1(raw, info.msgtype)

        elif info.serialization == "cdr":
            from mcap_ros2.decoder import DecoderFactory

            decoder = DecoderFactory().decoder_for("cdr", schema)
            if decoder is None:
                raise self.error(topic, f"mcap_ros2 cannot decode schema {schema.name}")
        else:
            raise self.error(topic, f"message encoding '{info.serialization}' is not supported (cdr/ros2msg, ros1/ros1msg)")
        self._decoders[topic] = decoder
        return decoder

    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        decoder = self._decoder(topic)
        try:
            return decoder(raw)
        except Exception as exc:
            raise self.error(topic, f"cannot decode a {self.topics[topic].msgtype} message ({type(exc).__name__}: {exception_text(exc)})") from None

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def open_mcap(path: Path, cfg: DatasetConfig | None = None) -> RosSequence:
    return RosSequence(McapSource(path), cfg)
