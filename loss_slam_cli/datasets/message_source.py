"""What a recording of ROS messages (a ROS1 bag, a ROS2 bag, an MCAP file) offers a reader.

Each container implements `MessageSource` (raw messages by topic and receive-time range, and
decoding to an attribute-style message object); everything above it (topic selection, stamps,
synchronisation, frames) is shared by `ros_sequence.RosSequence`.
"""

from __future__ import annotations

import abc
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.datasets.ros_messages import (
    HEADER_FIRST_TYPES,
    MessageError,
    header_stamp,
    nanoseconds_to_seconds,
    raw_header_stamp_ns,
)
from loss_slam_cli.errors import InputError


def exception_text(exc: BaseException) -> str:
    """A library exception as one line: its message, or its type when it has none."""
    return " ".join(str(exc).split()) or type(exc).__name__


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str  # normalised: pkg/msg/Type
    count: int | None  # None when the container does not say
    serialization: str  # cdr | ros1 | anything else (not readable)


@dataclass(frozen=True)
class MessageIndex:
    """Where the messages of one topic are, sorted by header stamp."""

    log_ns: np.ndarray  # receive (bag) time, int64 ns: the key to fetch a message again
    ordinal: np.ndarray  # position among the topic's messages with the same receive time
    stamps: np.ndarray  # float64 s: header stamp, receive time where the header stamp is zero


class MessageSource(abc.ABC):
    path: Path
    format: str
    topics: dict[str, TopicInfo]

    @abc.abstractmethod
    def raw_messages(
        self, topics: Collection[str], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[str, int, bytes | memoryview]]:
        """(topic, receive time ns, serialised message) of `topics`, start_ns <= time < stop_ns, in time order."""

    @abc.abstractmethod
    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        """Deserialise one message of `topic` into an attribute-style object."""

    def close(self) -> None:
        """Release the container."""

    def error(self, topic: str, problem: str) -> InputError:
        return InputError(self.path, f"topic {topic}: {problem}")

    def first_message(self, topic: str) -> Any | None:
        messages = self.raw_messages([topic])
        try:
            for _, _, raw in messages:
                return self.decode(topic, raw)
        finally:
            messages.close()  # type: ignore[attr-defined]
        return None

    def message_at(self, topic: str, log_ns: int, ordinal: int) -> Any:
        """The `ordinal`-th message of `topic` received at `log_ns` (an index entry)."""
        messages = self.raw_messages([topic], log_ns, log_ns + 1)
        try:
            for k, (_, _, raw) in enumerate(messages):
                if k == ordinal:
                    return self.decode(topic, raw)
        finally:
            messages.close()  # type: ignore[attr-defined]
        raise self.error(topic, f"message at receive time {log_ns} ns is missing (file changed since it was opened?)")


class StampIndexer:
    """Builds the MessageIndex of one topic from its raw messages, fed in receive-time order.

    Stamps are read from the raw header (12 bytes, no decoding) for header-first types.
    """

    def __init__(self, source: MessageSource, topic: str):
        self.source, self.topic = source, topic
        self.serialization = source.topics[topic].serialization
        self.fast = source.topics[topic].msgtype in HEADER_FIRST_TYPES
        self.log_times: list[int] = []
        self.ordinals: list[int] = []
        self.stamps: list[float] = []

    def add(self, log_ns: int, raw: bytes | memoryview) -> None:
        same_time = bool(self.log_times) and self.log_times[-1] == log_ns
        self.ordinals.append(self.ordinals[-1] + 1 if same_time else 0)
        self.log_times.append(log_ns)
        stamp: float | None = None
        if self.fast:
            try:
                stamp_ns = raw_header_stamp_ns(raw, self.serialization)
                stamp = None if stamp_ns is None else nanoseconds_to_seconds(stamp_ns)
            except MessageError:
                self.fast = False  # e.g. an XCDR2 encapsulation: decode this topic's messages instead
        if not self.fast:
            stamp = header_stamp(self.source.decode(self.topic, raw))
        self.stamps.append(nanoseconds_to_seconds(log_ns) if stamp is None else stamp)

    def build(self) -> MessageIndex:
        stamps = np.array(self.stamps, dtype=np.float64)
        order = np.argsort(stamps, kind="stable")
        return MessageIndex(
            np.array(self.log_times, dtype=np.int64)[order], np.array(self.ordinals, dtype=np.int64)[order], stamps[order]
        )
