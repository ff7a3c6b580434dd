"""The style discriminator f_theta: trajectory -> emotion space (SPEC §2), a PointNet-like network.

Per waypoint: ``h_n = elu(W_w x_n + b_w)``; pooling: ``z = [mean_n h_n, logsumexp_n h_n]``; then
``r = elu(W_h z + b_h)`` and ``f = tanh(W_o r + b_o)`` (3 outputs, kind ``"vad"``). The SEP baselines
use kind ``"cost"``: no head, the output is ``o = W_h z + b_h`` (no ELU) and the cost is mean(o^2).

Parameters (the HDF5 dataset names, shared with the CasADi back end):
``waypoint.weight`` (H1, F), ``waypoint.bias`` (H1,), ``hidden.weight`` (H2, 2 H1), ``hidden.bias``
(H2,), and for kind "vad" ``head.weight`` (3, H2), ``head.bias`` (3,).

Variable-length trajectories are batched with padding and a boolean mask (B, T); padded waypoints
take no part in either pooling.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from vadcli.model.network import (
    Architecture,
    NetworkKind,
    StyleTerm,
    check_weights,
    pad_arrays,
    weights_hash,
)

__all__ = ["Architecture", "NetworkKind", "StyleNet", "StyleTerm", "pad_features", "weights_hash"]


class StyleNet(nn.Module):
    def __init__(self, architecture: Architecture) -> None:
        super().__init__()
        self.architecture = architecture
        a = architecture
        self.waypoint = nn.Linear(a.feature_dim, a.waypoint_hidden, dtype=torch.float64)
        self.hidden = nn.Linear(2 * a.waypoint_hidden, a.trajectory_hidden, dtype=torch.float64)
        self.head = (
            nn.Linear(a.trajectory_hidden, a.outputs, dtype=torch.float64) if a.kind == "vad" else None
        )

    def forward(self, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """features (B, T, F), mask (B, T) bool -> (B, 3) VAD (kind "vad"; (B, 3 K) the members' VADs of a
        stacked ensemble) or (B, H2) (kind "cost")."""
        h = nn.functional.elu(self.waypoint(features))
        weights = mask.to(h.dtype)[..., None]
        mean = (h * weights).sum(1) / weights.sum(1).clamp(min=1.0)
        masked = torch.where(mask[..., None], h, torch.full_like(h, -torch.inf))
        pooled = torch.logsumexp(masked, dim=1)
        z = self.hidden(torch.cat([mean, pooled], -1))
        if self.head is None:
            return z
        return torch.tanh(self.head(nn.functional.elu(z)))

    def style_cost(
        self, features: torch.Tensor, mask: torch.Tensor, target: torch.Tensor | None
    ) -> torch.Tensor:
        """(B,) style cost: mean_d (f - e)^2 for kind "vad" (target (B, 3)), mean(o^2) for kind "cost"."""
        out = self(features, mask)
        if self.head is None:
            return (out**2).mean(-1)
        assert target is not None
        members = self.architecture.members
        if members == 1:
            return ((out - target) ** 2).mean(-1)
        each = out.reshape(out.shape[0], members, 3)
        if self.architecture.combine == "mean":
            return ((each.mean(1) - target) ** 2).mean(-1)
        return ((each - target[:, None, :]) ** 2).mean((1, 2))

    def l1_penalty(self) -> torch.Tensor:
        """Sum of |w| over weight matrices (not biases)."""
        total = self.waypoint.weight.abs().sum() + self.hidden.weight.abs().sum()
        if self.head is not None:
            total = total + self.head.weight.abs().sum()
        return total

    # ------------------------------------------------------------------- weights as arrays
    def weights(self) -> dict[str, np.ndarray]:
        return {name: tensor.detach().cpu().numpy().copy() for name, tensor in self.state_dict().items()}

    @staticmethod
    def check_weights(architecture: Architecture, weights: dict[str, np.ndarray], network: str = "") -> None:
        """The weights' names and shapes are the architecture's, every value finite."""
        check_weights(architecture, weights, network)

    @classmethod
    def from_weights(cls, architecture: Architecture, weights: dict[str, np.ndarray]) -> StyleNet:
        cls.check_weights(architecture, weights)
        net = cls(architecture)
        net.load_state_dict({k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in weights.items()})
        return net


def pad_features(features: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack variable-length (T_i, F) arrays into (B, T_max, F) and a (B, T_max) mask."""
    batch, mask = pad_arrays(features)
    return torch.as_tensor(batch), torch.as_tensor(mask)
