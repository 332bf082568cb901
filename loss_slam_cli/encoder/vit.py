"""A Vision Transformer in plain torch whose parameter names are those of the official DINO checkpoints.

`VisionTransformer(...).load_state_dict(torch.load("dino_deitsmall8_pretrain.pth"))` works unchanged:
`cls_token`, `pos_embed`, `patch_embed.proj.*`, `blocks.N.{norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2}.*`,
`norm.*`. On top of DINO's own model it has what dense descriptors need (Amir et al., "Deep ViT Features as
Dense Visual Descriptors"): a settable patch-embedding stride (overlapping patches), bicubic position-embedding
interpolation to any token grid, and `facets()`, which returns a layer's key / query / value / token facet and
its CLS-token attention, running only as far into the network as that needs.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from loss_slam_cli.encoder.vit_arch import ViTArch

FACETS = ("key", "query", "value", "token")


class PatchEmbed(nn.Module):
    """Image to patch tokens with one convolution; its stride may be set below the patch size."""

    def __init__(self, img_size: int = 224, patch_size: int = 8, in_chans: int = 3, embed_dim: int = 384):
        super().__init__()
        self.img_size = img_size
        self.patch_size = patch_size
        self.num_patches = (img_size // patch_size) ** 2
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int, qkv_bias: bool = True):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.scale = self.head_dim**-0.5
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)

    def split_qkv(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, T, D) -> query, key, value, each (B, heads, T, head_dim), unscaled (as Amir et al.'s facets)."""
        b, t, _ = x.shape
        qkv = self.qkv(x).reshape(b, t, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        return qkv[0], qkv[1], qkv[2]

    def attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        b, _, t, _ = q.shape
        # Fused (flash) attention: never materialises the T x T matrix, which at stride 4 is ~10k x 10k per head.
        out = F.scaled_dot_product_attention(q, k, v, scale=self.scale)
        return self.proj(out.transpose(1, 2).reshape(b, t, -1))

    def cls_attention(self, q: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """Softmax attention of the CLS token over all tokens: (B, heads, T). Only the CLS row is computed."""
        # In float32 even under autocast: bfloat16 logits of magnitude ~10 would be off by ~0.1 before the softmax.
        with torch.autocast(q.device.type, enabled=False):
            dtype = torch.promote_types(q.dtype, torch.float32)
            logits = (q[:, :, :1].to(dtype) @ k.to(dtype).transpose(-2, -1)) * self.scale
            return logits.softmax(dim=-1)[:, :, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.attend(*self.split_qkv(x))


class Block(nn.Module):
    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0, qkv_bias: bool = True):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads, qkv_bias=qkv_bias)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def finish(self, x: torch.Tensor, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """The rest of the block once q, k, v of norm1(x) are known."""
        x = x + self.attn.attend(q, k, v)
        return x + self.mlp(self.norm2(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.finish(x, *self.attn.split_qkv(self.norm1(x)))


class Facets(NamedTuple):
    """facet: (B, heads, T, head_dim) with T = 1 + gh * gw (CLS first), or None when not asked for.
    cls_attention: (B, heads, gh * gw), the CLS token's softmax attention over the patch tokens, or None.
    grid: (gh, gw) token grid."""

    facet: torch.Tensor | None
    cls_attention: torch.Tensor | None
    grid: tuple[int, int]


class VisionTransformer(nn.Module):
    """DINO's ViT (pre-norm blocks, CLS token, learned position embedding, LayerNorm eps 1e-6, GELU)."""

    def __init__(
        self,
        img_size: int = 224,
        patch_size: int = 8,
        embed_dim: int = 384,
        depth: int = 12,
        num_heads: int = 6,
        mlp_ratio: float = 4.0,
        qkv_bias: bool = True,
    ):
        super().__init__()
        self.arch = ViTArch(patch_size, embed_dim, depth, num_heads, mlp_ratio, img_size, qkv_bias)
        self.embed_dim = embed_dim
        self.num_heads = num_heads
        self.patch_embed = PatchEmbed(img_size, patch_size, 3, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, self.patch_embed.num_patches + 1, embed_dim))
        self.blocks = nn.ModuleList(Block(embed_dim, num_heads, mlp_ratio, qkv_bias) for _ in range(depth))
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.trunc_normal_(self.cls_token, std=0.02)
        self.apply(_init_weights)

    @classmethod
    def from_arch(cls, arch: ViTArch) -> "VisionTransformer":
        return cls(arch.img_size, arch.patch_size, arch.embed_dim, arch.depth, arch.num_heads, arch.mlp_ratio, arch.qkv_bias)

    @property
    def patch_size(self) -> int:
        return self.patch_embed.patch_size

    @property
    def depth(self) -> int:
        return len(self.blocks)

    @property
    def stride(self) -> int:
        return int(self.patch_embed.proj.stride[0])

    def set_stride(self, stride: int) -> None:
        """Overlapping patches: the patch embedding moves `stride` pixels instead of a whole patch."""
        if not 1 <= stride <= self.patch_size:
            raise ValueError(f"stride must be between 1 and the patch size {self.patch_size}, got {stride}")
        self.patch_embed.proj.stride = (stride, stride)

    def grid_shape(self, height: int, width: int) -> tuple[int, int]:
        """Token grid of a height x width image at the current stride."""
        p, s = self.patch_size, self.stride
        if height < p or width < p:
            raise ValueError(f"image {height}x{width} is smaller than one {p}x{p} patch")
        return 1 + (height - p) // s, 1 + (width - p) // s

    def layer_index(self, layer: int) -> int:
        """A block index, negative counting from the end (-1 = last)."""
        if not -self.depth <= layer < self.depth:
            raise ValueError(f"layer {layer} does not exist: the model has {self.depth} blocks (0..{self.depth - 1})")
        return layer % self.depth

    def interpolate_pos_encoding(self, grid_h: int, grid_w: int) -> torch.Tensor:
        """Position embedding for a gh x gw grid, (1, 1 + gh*gw, D): bicubic, computed as DINO and Amir et al. do
        (scale factors from the grid plus 0.1, so the output size rounds down to exactly gh x gw)."""
        n = self.pos_embed.shape[1] - 1
        side = int(math.sqrt(n))
        if grid_h == grid_w == side:
            return self.pos_embed
        if torch.is_grad_enabled():
            return self._interpolate_pos_encoding(grid_h, grid_w, side)
        # Inference sees the same grids for every frame: keep results while the parameter is unchanged.
        version = (self.pos_embed.data_ptr(), self.pos_embed._version, self.pos_embed.device, self.pos_embed.dtype)
        cache = self.__dict__.setdefault("_pos_cache", {})
        hit = cache.get((grid_h, grid_w))
        if hit is None or hit[0] != version:
            if len(cache) >= 8:
                cache.clear()
            hit = cache[(grid_h, grid_w)] = (version, self._interpolate_pos_encoding(grid_h, grid_w, side))
        return hit[1]

    def _interpolate_pos_encoding(self, grid_h: int, grid_w: int, side: int) -> torch.Tensor:
        cls_pos, patch_pos = self.pos_embed[:, :1], self.pos_embed[:, 1:]
        dim = self.pos_embed.shape[-1]
        patch_pos = F.interpolate(
            patch_pos.reshape(1, side, side, dim).permute(0, 3, 1, 2),
            scale_factor=((grid_h + 0.1) / side, (grid_w + 0.1) / side),
            mode="bicubic",
            align_corners=False,
            recompute_scale_factor=False,
        )
        assert patch_pos.shape[-2:] == (grid_h, grid_w)
        return torch.cat((cls_pos, patch_pos.permute(0, 2, 3, 1).reshape(1, grid_h * grid_w, dim)), dim=1)

    def prepare_tokens(self, x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, int]]:
        """(B, 3, H, W) normalised image -> tokens (B, 1 + gh*gw, D) with position embedding, and (gh, gw)."""
        grid = self.grid_shape(x.shape[-2], x.shape[-1])
        tokens = self.patch_embed(x)
        tokens = torch.cat((self.cls_token.expand(x.shape[0], -1, -1).to(tokens.dtype), tokens), dim=1)
        return tokens + self.interpolate_pos_encoding(*grid), grid

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """CLS output after the final norm, (B, D), as DINO's backbone returns."""
        tokens, _ = self.prepare_tokens(x)
        for block in self.blocks:
            tokens = block(tokens)
        return self.norm(tokens)[:, 0]

    def facets(self, x: torch.Tensor, layer: int, facet: str | None = "key", cls_attention: bool = False) -> Facets:
        """The `facet` of block `layer` (key / query / value: its attention's inputs; token: its output), split
        into heads, and/or that block's CLS attention per head. Blocks after `layer` are not run; for key /
        query / value not even the rest of block `layer`."""
        if facet is not None and facet not in FACETS:
            raise ValueError(f"unknown facet '{facet}' (known: {', '.join(FACETS)})")
        layer = self.layer_index(layer)
        tokens, grid = self.prepare_tokens(x)
        for block in self.blocks[:layer]:
            tokens = block(tokens)
        block = self.blocks[layer]
        q, k, v = block.attn.split_qkv(block.norm1(tokens))
        attention = block.attn.cls_attention(q, k)[:, :, 1:] if cls_attention else None
        if facet == "token":
            out = block.finish(tokens, q, k, v)
            b, t, d = out.shape
            chosen = out.reshape(b, t, self.num_heads, d // self.num_heads).transpose(1, 2)
        else:
            chosen = {"query": q, "key": k, "value": v, None: None}[facet]
        return Facets(chosen, attention, grid)


def _init_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)


def vit_tiny(patch_size: int = 16, **kwargs: Any) -> VisionTransformer:
    """DeiT-Tiny shapes (192-D, 12 blocks, 3 heads), as in DINO's vision_transformer.py."""
    return VisionTransformer(patch_size=patch_size, embed_dim=192, depth=12, num_heads=3, **kwargs)


def vit_small(patch_size: int = 16, **kwargs: Any) -> VisionTransformer:
    """ViT-S (384-D, 12 blocks, 6 heads): DINO's dino_vits8 / dino_vits16."""
    return VisionTransformer(patch_size=patch_size, embed_dim=384, depth=12, num_heads=6, **kwargs)


def vit_base(patch_size: int = 16, **kwargs: Any) -> VisionTransformer:
    """ViT-B (768-D, 12 blocks, 12 heads): DINO's dino_vitb8 / dino_vitb16."""
    return VisionTransformer(patch_size=patch_size, embed_dim=768, depth=12, num_heads=12, **kwargs)
