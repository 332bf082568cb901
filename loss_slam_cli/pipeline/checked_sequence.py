"""An open sequence whose frames are checked as the stages read them: a frame of another size than the first
(lifted with the wrong K otherwise), depth not the colour's size, and depth with no valid reading at all (said
once, in a notice), all before a stage can turn them into silently wrong objects."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from loss_slam_cli.config import DatasetConfig

from loss_slam_cli.frame import Frame
from loss_slam_cli.plausibility import FrameSizeCheck, check_depth_readings, check_depth_size


class CheckedSequence:
    def __init__(self, sequence: Any, source: str | Path):
        self._sequence = sequence
        self._source = source
        self._sizes = FrameSizeCheck(source)
        self._depth_said = False

    def __len__(self) -> int:
        return len(self._sequence)

    def __getitem__(self, index: int) -> Frame:
        frame = self._sequence[index]
        self._sizes(index, frame.rgb)
        check_depth_size(index, frame.rgb, frame.depth, self._source)
        if not self._depth_said and frame.depth is not None:
            self._depth_said = not check_depth_readings(index, frame.depth, self._source)
        return frame

    def __getattr__(self, name: str) -> Any:  # everything else is the sequence's own
        return getattr(self._sequence, name)


@contextmanager
def open_checked(path: Path, dataset_cfg: DatasetConfig) -> Iterator[CheckedSequence]:
    """`datasets.open_sequence`, its frames checked as they are read."""
    from loss_slam_cli.datasets import open_sequence

    with open_sequence(path, dataset_cfg) as sequence:
        yield CheckedSequence(sequence, path)
