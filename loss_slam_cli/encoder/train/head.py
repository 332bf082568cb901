"""The DINO projection head: an MLP, an L2-normalised bottleneck and a weight-normalised last layer."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class DINOHead(nn.Module):
    """in_dim -> MLP (n_layers, GELU, optional BatchNorm) -> bottleneck -> L2 norm -> K logits.

    The last layer is weight-normalised, W_k = g_k v_k / |v_k| (Salimans & Kingma), with g = 1 at the start;
    `norm_last_layer` keeps g fixed at 1 (official DINO's default for ViTs), so the logits are cosines.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden_dim: int = 2048,
        bottleneck_dim: int = 256,
        n_layers: int = 3,
        use_bn: bool = False,
        norm_last_layer: bool = True,
    ):
        super().__init__()
        layers: list[nn.Module] = []
        dims = [in_dim] + [hidden_dim] * (max(n_layers, 1) - 1) + [bottleneck_dim]
        for i in range(len(dims) - 1):
            layers.append(nn.Linear(dims[i], dims[i + 1]))
            if i < len(dims) - 2:
                if use_bn:
                    layers.append(nn.BatchNorm1d(dims[i + 1]))
                layers.append(nn.GELU())
        self.mlp = nn.Sequential(*layers)
        for m in self.mlp.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)
        v = torch.empty(out_dim, bottleneck_dim)
        nn.init.kaiming_uniform_(v, a=5**0.5)  # nn.Linear's default, as the official head gets
        self.last_layer_v = nn.Parameter(v)
        self.last_layer_g = nn.Parameter(torch.ones(out_dim, 1), requires_grad=not norm_last_layer)

    def last_layer_parameters(self) -> list[nn.Parameter]:
        return [p for p in (self.last_layer_v, self.last_layer_g) if p.requires_grad]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = F.normalize(self.mlp(x), dim=-1)
        w = self.last_layer_g * F.normalize(self.last_layer_v, dim=-1)
        return z @ w.t()
