"""What a recording of ROS messages (a ROS1 bag, a ROS2 bag, an MCAP file) offers a reader.

Each container implements `MessageSource` (raw messages by topic and receive-time range, and
decoding to an attribute-style message object); everything above it (topic selection, stamps,
synchronisation, frames) is shared by `ros_sequence.RosSequence`.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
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
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[int, bytes | memoryview]]:
        """(receive time ns, serialised message) of `topic` with start_ns <= time < stop_ns, in time order."""

    @abc.abstractmethod
    def decode(self, topic: str, raw: bytes | memoryview) -> Any:
        """Deserialise one message of `topic` into an attribute-style object."""

    def close(self) -> None:
        """Release the container."""

    def error(self, topic: str, problem: str) -> InputError:
        return InputError(self.path, f"topic {topic}: {problem}")

    def first_message(self, topic: str) -> Any | None:
        messages = self.raw_messages(topic)
        try:
            for _, raw in messages:
                return self.decode(topic, raw)
        finally:
            messages.close()  # type: ignore[attr-defined]
        return None

    def decoded_messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        for log_ns, raw in self.raw_messages(topic):
            yield log_ns, self.decode(topic, raw)

    def message_at(self, topic: str, log_ns: int, ordinal: int) -> Any:
        """The `ordinal`-th message of `topic` received at `log_ns` (an index entry)."""
        for k, (_, raw) in enumerate(self.raw_messages(topic, log_ns, log_ns + 1)):
            if k == ordinal:
                return self.decode(topic, raw)
        raise self.error(topic, f"message at receive time {log_ns} ns is missing (file changed since it was opened?)")

    def index(self, topic: str) -> MessageIndex:
        """Stamps of every message of `topic`, read from the raw header when possible (no decoding)."""
        info = self.topics[topic]
        fast = info.msgtype in HEADER_FIRST_TYPES
        log_times: list[int] = []
        ordinals: list[int] = []
        stamps: list[float] = []
        previous, ordinal = None, 0
        for log_ns, raw in self.raw_messages(topic):
            ordinal = ordinal + 1 if log_ns == previous else 0
            previous = log_ns
            stamp: float | None = None
            if fast:
                try:
                    stamp_ns = raw_header_stamp_ns(raw, info.serialization)
                    stamp = None if stamp_ns is None else nanoseconds_to_seconds(stamp_ns)
                except MessageError:
                    fast = False  # e.g. an XCDR2 encapsulation: decode this topic's messages instead
            if not fast:
                stamp = header_stamp(self.decode(topic, raw))
            log_times.append(log_ns)
            ordinals.append(ordinal)
            stamps.append(nanoseconds_to_seconds(log_ns) if stamp is None else stamp)
        order = np.argsort(np.array(stamps, dtype=np.float64), kind="stable")
        return MessageIndex(
            np.array(log_times, dtype=np.int64)[order],
            np.array(ordinals, dtype=np.int64)[order],
            np.array(stamps, dtype=np.float64)[order],
        )
