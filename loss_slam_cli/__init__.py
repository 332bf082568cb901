"""loss-slam: lightweight open-set object-level semantic SLAM for RGB-D robots."""

__version__ = "0.1.0"
