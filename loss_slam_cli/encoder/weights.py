"""Finding, reading and checking ViT weights.

Resolution order for an official DINO model: an explicit file (`--weights FILE`); the torch hub cache
(`$TORCH_HOME/hub/checkpoints/<official file name>`); a download from the official URL, only when the caller
allows it (`--download`, or a DINO encoder named explicitly). Nothing else: no silent random weights.

Accepted files: a bare backbone state dict (the official `*_pretrain.pth`), DINO's full training checkpoints
(`teacher` / `student` entries whose keys start with `backbone.` / `module.`), or a dict with `state_dict` or
`model` plus an optional `arch` entry (a `ViTArch` as a dict, for models whose head count cannot be read from
shapes). A file that does not fit the model is a one-line error naming the keys or shapes that are off.
"""

from __future__ import annotations

import argparse
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from loss_slam_cli.encoder.official import OFFICIAL_MODELS, hub_checkpoint_dir
from loss_slam_cli.encoder.vit import VisionTransformer
from loss_slam_cli.encoder.vit_arch import ViTArch
from loss_slam_cli.errors import InputError, UsageError
from loss_slam_cli.input_files import sha256_file


class MissingWeightsError(UsageError):
    """No weights for an encoder that needs them (the caller may fall back to another encoder)."""


@dataclass(frozen=True)
class Checkpoint:
    """A backbone state dict with the official key names, where it came from and the file's sha256."""

    state_dict: dict[str, torch.Tensor]
    path: Path
    sha256: str
    source: str  # "file" | "hub-cache" | "download"
    arch: ViTArch | None = None  # from an `arch` entry in the file, if it has one


def load_torch_file(path: str | Path, what: str = "weights file") -> Any:
    """torch.load with weights_only=True: tensors, containers and numbers only, so a planted pickle cannot run.

    Every way the file can fail (not a file, text, truncated, pickled objects) is a one-line InputError."""
    import warnings

    path = Path(path)
    if path.is_dir():
        raise InputError(path, f"is a folder, expected a {what}")
    if not path.is_file():
        raise InputError(path, f"no such {what}")
    try:
        with warnings.catch_warnings(), torch.serialization.safe_globals([argparse.Namespace]):
            warnings.simplefilter("ignore")  # torch warns about pickle protocols: one error line is enough
            # DINO's full checkpoints also pickle their argparse options: the one class allowed besides tensors.
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        culprit = _unsafe_global(str(exc))
        if culprit or _starts_like_a_pickle(path):
            raise InputError(path, f"refused: it holds pickled Python objects{culprit}, which could run code; "
                                   "only tensors and plain values are loaded (weights_only=True)") from None
        if _is_text(path):
            raise InputError(path, f"a text file, not a PyTorch {what}") from None
        raise InputError(path, f"not a PyTorch {what} (the safe loader cannot read it: {_unpickler_problem(exc)})") from None
    except MemoryError:
        raise InputError(path, f"not a PyTorch {what} (it asks for more memory than there is)") from None
    except Exception as exc:  # torch raises KeyError, RuntimeError, EOFError, ... for text and damaged files
        if _is_text(path):
            raise InputError(path, f"a text file, not a PyTorch {what}") from None
        raise InputError(path, f"not a PyTorch {what} ({type(exc).__name__}: {_first_line(exc)})") from None


def _is_text(path: Path) -> bool:
    with open(path, "rb") as fh:
        head = fh.read(4096)
    try:
        return b"\0" not in head and bool(head.decode("utf-8").strip())
    except UnicodeDecodeError:
        return False


def _unsafe_global(message: str) -> str:
    """The class or function a refused pickle names (`posix.system`, ...), as " (NAME)", else ""."""
    import re

    found = re.search(r"GLOBAL ([\w.]+)", message)
    return f" ({found.group(1)})" if found else ""


def _unpickler_problem(exc: BaseException) -> str:
    import re

    found = re.search(r"WeightsUnpickler error:\s*(.+)", str(exc))
    return found.group(1).strip().splitlines()[0][:80] if found else _first_line(exc)


def _starts_like_a_pickle(path: Path) -> bool:
    """A bare pickle (not torch's zip format) of protocol 2 or later: torch's safe loader refuses it."""
    with open(path, "rb") as fh:
        return fh.read(2) in (b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:120]


def read_checkpoint(path: str | Path, source: str = "file") -> Checkpoint:
    """Load a weights file and unwrap it to a backbone state dict with the official key names."""
    path = Path(path)
    raw = load_torch_file(path, "weights file")
    state, arch = _unwrap(raw, path)
    return Checkpoint(state, path, sha256_file(path), source, arch)


def _unwrap(raw: Any, path: Path) -> tuple[dict[str, torch.Tensor], ViTArch | None]:
    if not isinstance(raw, Mapping):
        raise InputError(path, f"not a state dict (a {type(raw).__name__})")
    arch = None
    if isinstance(raw.get("arch"), Mapping):
        try:
            arch = ViTArch.from_dict(dict(raw["arch"]))
        except (TypeError, ValueError) as exc:
            raise InputError(path, f"bad 'arch' entry ({exc})") from None
    for key in ("teacher", "student", "state_dict", "model"):  # DINO evaluates the teacher: prefer it
        if isinstance(raw.get(key), Mapping):
            raw = raw[key]
            break
    state = {k: v for k, v in raw.items() if isinstance(v, torch.Tensor)}
    if not state:
        raise InputError(path, "holds no tensors (keys: " + ", ".join(list(map(str, raw))[:6]) + ")")
    state = {k.removeprefix("module."): v for k, v in state.items()}
    if any(k.startswith("backbone.") for k in state):  # a full checkpoint: keep the backbone, drop the DINO head
        state = {k.removeprefix("backbone."): v for k, v in state.items() if k.startswith("backbone.")}
    return state, arch


def arch_from_state_dict(state: Mapping[str, torch.Tensor], num_heads: int | None = None) -> ViTArch:
    """Read a ViT's shapes from its state dict; the head count is not in the shapes (default: 64-D heads)."""
    try:
        proj = state["patch_embed.proj.weight"]
        pos = state["pos_embed"]
        fc1 = state["blocks.0.mlp.fc1.weight"]
    except KeyError as exc:
        raise ValueError(f"missing key {exc.args[0]}") from None
    embed_dim, patch = int(proj.shape[0]), int(proj.shape[-1])
    depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("blocks."))
    side = int(round((pos.shape[1] - 1) ** 0.5))
    heads = num_heads or max(1, embed_dim // 64)
    return ViTArch(
        patch_size=patch,
        embed_dim=embed_dim,
        depth=depth,
        num_heads=heads,
        mlp_ratio=fc1.shape[0] / embed_dim,
        img_size=side * patch,
        qkv_bias="blocks.0.attn.qkv.bias" in state,
    )


def load_into(model: VisionTransformer, checkpoint: Checkpoint, what: str) -> None:
    """Copy the weights into `model`, or raise one line naming the missing / unexpected keys and wrong shapes.

    A square position embedding of another length is accepted (it is interpolated per image anyway)."""
    state = dict(checkpoint.state_dict)
    expected = model.state_dict()
    pos = state.get("pos_embed")
    if pos is not None and pos.ndim == 3 and pos.shape[2] == model.embed_dim and _is_square(pos.shape[1] - 1):
        model.pos_embed = torch.nn.Parameter(torch.zeros_like(pos, dtype=model.pos_embed.dtype, device=model.pos_embed.device))
        expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    wrong = [
        f"{k} is {tuple(state[k].shape)}, expected {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    problems = []
    if missing:
        problems.append("missing " + _few(missing))
    if unexpected:
        problems.append("unexpected " + _few(unexpected))
    if wrong:
        problems.append("wrong shape: " + _few(wrong))
    if problems:
        held = _describe_held(state)
        raise InputError(checkpoint.path, f"does not fit {what}{held}: " + "; ".join(problems))
    model.load_state_dict({k: v.float() for k, v in state.items()}, assign=True)


def vit_for_loading(arch: ViTArch) -> VisionTransformer:
    """A ViT without initialised weights (built on the meta device: no time spent on random init), to be
    filled by `load_into`, which checks that the checkpoint supplies every tensor."""
    with torch.device("meta"):
        return VisionTransformer.from_arch(arch)


def _describe_held(state: Mapping[str, torch.Tensor]) -> str:
    try:
        arch = arch_from_state_dict(state)
    except (ValueError, IndexError):
        return ""
    return f" (it holds a {arch.embed_dim}-D, {arch.depth}-block ViT with {arch.patch_size}-pixel patches)"


def _is_square(n: int) -> bool:
    return n > 0 and int(round(n**0.5)) ** 2 == n


def _few(items: list[str], shown: int = 3) -> str:
    more = f" (+{len(items) - shown} more)" if len(items) > shown else ""
    return ", ".join(items[:shown]) + more


Downloader = Callable[..., Any]


def resolve_official(
    name: str,
    weights: str | Path | None,
    download: bool,
    downloader: Downloader | None = None,
) -> Checkpoint:
    """Weights for the official model `name`: explicit file, then hub cache, then (if allowed) the official URL."""
    if weights:
        return read_checkpoint(weights, "file")
    official = OFFICIAL_MODELS[name]
    cached = hub_checkpoint_dir() / official.file_name
    if cached.is_file():
        return read_checkpoint(cached, "hub-cache")
    if not download:
        raise MissingWeightsError(
            f"no weights for {name}: pass --weights FILE, put {official.file_name} in {hub_checkpoint_dir()}, "
            f"or add --download to fetch {official.url}"
        )
    fetch = downloader or torch.hub.load_state_dict_from_url
    try:
        fetch(official.url, model_dir=str(hub_checkpoint_dir()), map_location="cpu", file_name=official.file_name)
    except (OSError, RuntimeError, ValueError) as exc:  # URLError is an OSError
        raise MissingWeightsError(f"could not download {official.url} ({exc}); pass --weights FILE instead") from None
    if not cached.is_file():
        raise MissingWeightsError(f"downloading {official.url} did not produce {cached}")
    return read_checkpoint(cached, "download")
