"""The networks: the thesis's sigmoid MLP (chapter 3, appendix B) and the modern per-frame arm MLP.

Both map ``(N, D)`` float32 inputs to ``(N, K)`` outputs and export to ONNX as a plain feed-forward graph.
"""

from __future__ import annotations

import torch
from torch import nn


class ThesisMLP(nn.Module):
    """A 6xHxHx2 (or 6xHx2) multi-layered perceptron of sigmoid units (3.1.2), weights and biases initialised
    uniformly in [-0.5, 0.5] (appendix B). Outputs are in (0, 1) like the thesis's normalised pitch and yaw."""

    def __init__(self, n_in: int = 6, hidden=(8, 8), n_out: int = 2):
        super().__init__()
        sizes = [n_in, *[h for h in hidden if h > 0], n_out]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        for layer in self.layers:
            nn.init.uniform_(layer.weight, -0.5, 0.5)
            nn.init.uniform_(layer.bias, -0.5, 0.5)
        self.shape = "x".join(str(s) for s in [n_in, *hidden, n_out])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            x = torch.sigmoid(layer(x))
        return x


class ArmMLP(nn.Module):
    """The modern model: inputs standardised inside the network (mean/std from the training set, so the ONNX file
    carries its own normalisation), SiLU hidden layers, linear outputs (e.g. the swivel's cos and sin). ``dropout``
    > 0 drops that share of each hidden layer's outputs while training (identity in eval mode and in ONNX)."""

    def __init__(self, n_in: int, hidden=(128, 128), n_out: int = 2, dropout: float = 0.0):
        super().__init__()
        self.register_buffer("x_mean", torch.zeros(n_in))
        self.register_buffer("x_std", torch.ones(n_in))
        sizes = [n_in, *hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.SiLU()] + ([nn.Dropout(dropout)] if dropout > 0 else [])
        layers.append(nn.Linear(sizes[-1], n_out))
        self.net = nn.Sequential(*layers)
        self.shape = "x".join(str(s) for s in [n_in, *hidden, n_out])

    def set_normalisation(self, x: torch.Tensor) -> None:
        """Input mean and standard deviation from training inputs (N, D)."""
        self.x_mean.copy_(x.mean(0))
        self.x_std.copy_(x.std(0).clamp_min(1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.x_mean) / self.x_std)


class SwivelMixture(nn.Module):
    """K swivel hypotheses and their logits from one :class:`ArmMLP` (``3K`` linear outputs: K (cos, sin) pairs,
    then K logits), trained winner-takes-all (:meth:`pattern_loss`). The graph outputs the (cos, sin) of the most
    likely hypothesis, so the file stays a ``swivel`` v1 model and an ensemble of them averages those picks."""

    def __init__(self, n_in: int, hidden=(128, 128), k: int = 3, ce_weight: float = 0.05, relax: float = 0.05):
        super().__init__()
        self.k, self.ce_weight, self.relax = int(k), float(ce_weight), float(relax)
        self.net = ArmMLP(n_in, hidden, 3 * self.k)
        self.shape = f"{self.net.shape}(mixture {self.k})"

    def set_normalisation(self, x: torch.Tensor) -> None:
        self.net.set_normalisation(x)

    def hypotheses(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(swivels (N, K, 2), logits (N, K))."""
        out = self.net(x)
        return out[:, : 2 * self.k].reshape(-1, self.k, 2), out[:, 2 * self.k:]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u, logits = self.hypotheses(x)
        best = (logits >= logits.max(1, keepdim=True).values).float()
        best = best / best.sum(1, keepdim=True)   # ties share
        return (u * best[:, :, None]).sum(1)

    def pattern_loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """Per-pattern loss (B,): the radius-weighted SSE/2 of the closest hypothesis (plus ``relax`` of the
        others' mean, so none dies), and the cross-entropy of the logits against that winner."""
        u, logits = self.hypotheses(x)
        sse = 0.5 * ((u - y[:, None, :]) ** 2).sum(2) * (w**2)[:, None]
        best = sse.min(1)
        wta = (1 - self.relax) * best.values + self.relax * sse.mean(1)
        ce = nn.functional.cross_entropy(logits, best.indices, reduction="none")
        return wta + self.ce_weight * ce * (w**2).mean()


class Ensemble(nn.Module):
    """The mean output of several trained networks of the same input and output layout (one ONNX graph).
    For ``swivel`` outputs the mean (cos, sin) is decoded by its angle, i.e. a circular mean."""

    def __init__(self, members: list[nn.Module]):
        super().__init__()
        self.members = nn.ModuleList(members)
        shapes = [m.shape for m in members]
        self.shape = " + ".join(f"{shapes.count(s)}x[{s}]" for s in dict.fromkeys(shapes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(x) for m in self.members]).mean(0)


class FirstInputs(nn.Module):
    """A network that reads only the first ``n`` inputs: a per-frame ``hand6d`` model inside a ``hand6d-window``
    ensemble (the window layout starts with the 10 ``hand6d`` columns)."""

    def __init__(self, net: nn.Module, n: int):
        super().__init__()
        self.net, self.n = net, int(n)
        self.shape = f"{net.shape}(first {n})"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:, : self.n])
