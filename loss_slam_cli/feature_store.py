"""The feature store: per-frame descriptors and saliency written by `extract`, read by `segment`.

Layout under a run folder:

    RUN/features/manifest.json        encoder, weights sha256, every parameter, package version
    RUN/features/frame_000123.npz     one frame: see FrameFeatures

Each frame file holds `descriptors` (gh x gw x D, float16), `saliency` (gh x gw, float32, 0..1),
`timestamp` (float64), `frame_index` (int), `load_shape` (H, W of the resized image the grid covers),
`patch_size` and `stride` (pixels at load size). Descriptor (i, j) covers the pixels
[i*stride, i*stride + patch) x [j*stride, j*stride + patch) of the load-size image.
Files are written atomically; a file that fails to load is treated as missing (and redone).
Every frame of a store has the descriptor size its manifest's encoder names (`encoder.descriptor_dim`; in a
store written by hand without it, the size of the first frame read): `read` refuses a frame of another size.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loss_slam_cli.atomic import save_npz_atomic, write_text_atomic
from loss_slam_cli.errors import InputError
from loss_slam_cli.formats.features import FeatureManifest
from loss_slam_cli.formats.validation import parse
from loss_slam_cli.input_files import note_sha256, read_text

MANIFEST = "manifest.json"


@dataclass
class FrameFeatures:
    frame_index: int
    timestamp: float
    descriptors: np.ndarray
    saliency: np.ndarray
    load_shape: tuple[int, int]
    patch_size: int
    stride: int

    @property
    def grid_shape(self) -> tuple[int, int]:
        return int(self.descriptors.shape[0]), int(self.descriptors.shape[1])


FEATURES_DIR = "features"


class FeatureStore:
    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.root = self.run_dir / FEATURES_DIR
        self._descriptor_dim: int | None = None  # the store's descriptor size, once known

    def frame_path(self, frame_index: int) -> Path:
        return self.root / f"frame_{frame_index:06d}.npz"

    def exists(self) -> bool:
        return (self.root / MANIFEST).is_file()

    def read_manifest(self) -> dict[str, Any]:
        """The manifest, checked against formats.FeatureManifest (a wrong structure is a one-line InputError)."""
        path = self.root / MANIFEST
        if not path.exists() and not path.is_symlink():
            raise InputError(self.run_dir, "no feature store here (run `loss-slam extract` first)")
        try:
            data = json.loads(read_text(path, "feature-store manifest"))
        except (json.JSONDecodeError, InputError) as exc:
            problem = exc.problem if isinstance(exc, InputError) else "not JSON"
            raise InputError(path, f"corrupt feature-store manifest ({problem})") from None
        if not isinstance(data, dict):
            raise InputError(path, f"corrupt feature-store manifest (a JSON {type(data).__name__}, not an object)")
        parsed = parse(FeatureManifest, data, path)
        self._descriptor_dim = parsed.encoder.descriptor_dim if parsed.encoder is not None else None
        return data

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        write_text_atomic(self.root / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        self._descriptor_dim = (manifest.get("encoder") or {}).get("descriptor_dim")

    def indices(self) -> list[int]:
        """Frame indices with a file present (not checked for corruption)."""
        if not self.root.is_dir():
            return []
        out = []
        for p in self.root.glob("frame_*.npz"):
            try:
                out.append(int(p.stem.split("_")[1]))
            except ValueError:
                continue
        return sorted(out)

    def write(self, f: FrameFeatures) -> None:
        """The frame's file, written atomically; its digest is noted for segment's cache key (note_sha256)."""
        path = self.frame_path(f.frame_index)
        data = save_npz_atomic(
            path,
            descriptors=np.asarray(f.descriptors, dtype=np.float16),
            saliency=np.asarray(f.saliency, dtype=np.float32),
            timestamp=np.float64(f.timestamp),
            frame_index=np.int64(f.frame_index),
            load_shape=np.asarray(f.load_shape, dtype=np.int64),
            patch_size=np.int64(f.patch_size),
            stride=np.int64(f.stride),
        )
        note_sha256(path, data)

    def is_valid(self, frame_index: int) -> bool:
        try:
            self.read(frame_index)
            return True
        except InputError:
            return False

    def read(self, frame_index: int) -> FrameFeatures:
        path = self.frame_path(frame_index)
        try:
            with np.load(path) as z:
                desc = z["descriptors"]
                sal = z["saliency"]
                ff = FrameFeatures(
                    frame_index=int(z["frame_index"]),
                    timestamp=float(z["timestamp"]),
                    descriptors=desc,
                    saliency=sal,
                    load_shape=(int(z["load_shape"][0]), int(z["load_shape"][1])),
                    patch_size=int(z["patch_size"]),
                    stride=int(z["stride"]),
                )
        except FileNotFoundError:
            raise InputError(path, "missing feature file") from None
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(path, f"corrupt feature file ({type(exc).__name__})") from None
        if desc.ndim != 3 or sal.shape != desc.shape[:2]:
            raise InputError(path, f"corrupt feature file (descriptors {desc.shape}, saliency {sal.shape})")
        self._check_descriptor_size(path, frame_index, int(desc.shape[-1]))
        return ff

    def _check_descriptor_size(self, path: Path, frame_index: int, size: int) -> None:
        if self._descriptor_dim is None and self.exists():
            self.read_manifest()
        if self._descriptor_dim is None:
            self._descriptor_dim = size
        elif size != self._descriptor_dim:
            raise InputError(path, f"frame {frame_index}: descriptors of size {size}, the store's are of size "
                                   f"{self._descriptor_dim} (features of another encoder mixed in?)")
