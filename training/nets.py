"""The networks: the thesis's sigmoid MLP (chapter 3, appendix B), the modern per-frame arm MLP, and two
sequence models over the lags of a ``hand6d-window`` input row (a causal convolution, a GRU).

All map ``(N, D)`` float32 inputs to ``(N, K)`` outputs and export to ONNX as a stateless per-frame graph (the
sequence models rebuild their lag sequence from the one input row every frame).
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


def lag_columns(n_in: int) -> list[int]:
    """The input columns of a ``hand6d-window`` row (``10 + 9 * L``: the 10 ``hand6d`` columns, then 9 velocity
    columns per lag, shortest lag first) as a lag sequence oldest first: ``L`` steps of 19 columns, the
    ``hand6d`` columns then that lag's velocities (``[..., 10 + 9 * i, ..., 18 + 9 * i]`` for lag ``i``)."""
    n_lags, rest = divmod(n_in - 10, 9)
    if n_lags < 1 or rest:
        raise ValueError(f"{n_in} inputs are not a hand6d-window row (10 + 9 per lag)")
    return [c for i in reversed(range(n_lags)) for c in [*range(10), *range(10 + 9 * i, 19 + 9 * i)]]


class LagSequence(nn.Module):
    """Standardised ``hand6d-window`` inputs as a sequence ``(N, L, 19)`` over the lags, oldest first (one Gather
    in the graph); the base of :class:`LagConv` and :class:`LagGRU`."""

    def __init__(self, n_in: int):
        super().__init__()
        self.register_buffer("x_mean", torch.zeros(n_in))
        self.register_buffer("x_std", torch.ones(n_in))
        self.register_buffer("cols", torch.tensor(lag_columns(n_in)))
        self.n_lags = (n_in - 10) // 9

    def set_normalisation(self, x: torch.Tensor) -> None:
        """Input mean and standard deviation from training inputs (N, D)."""
        self.x_mean.copy_(x.mean(0))
        self.x_std.copy_(x.std(0).clamp_min(1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.x_mean) / self.x_std)[:, self.cols].reshape(-1, self.n_lags, 19)


class LagConv(nn.Module):
    """A causal 1-D convolution over the lag sequence (:class:`LagSequence`): one kernel-3 layer per ``hidden``
    width, dilations 1, 2, 4, ... (left padding only), SiLU; a linear head on the newest step."""

    def __init__(self, n_in: int, hidden=(128, 128), n_out: int = 2, kernel: int = 3):
        super().__init__()
        self.seq = LagSequence(n_in)
        sizes = [19, *hidden]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            d = 2**i
            layers += [nn.ConstantPad1d(((kernel - 1) * d, 0), 0.0), nn.Conv1d(a, b, kernel, dilation=d), nn.SiLU()]
        self.conv = nn.Sequential(*layers)
        self.head = nn.Linear(sizes[-1], n_out)
        self.shape = f"conv{'x'.join(str(h) for h in hidden)}(k{kernel}, {self.seq.n_lags} lags)x{n_out}"

    def set_normalisation(self, x: torch.Tensor) -> None:
        self.seq.set_normalisation(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv(self.seq(x).transpose(1, 2))  # (N, C, L)
        return self.head(h[:, :, -1])


class LagGRU(nn.Module):
    """A GRU over the lag sequence (:class:`LagSequence`, oldest to newest), ``len(hidden)`` layers of
    ``hidden[0]`` units; a linear head on the last hidden state. No state is kept between calls."""

    def __init__(self, n_in: int, hidden=(128,), n_out: int = 2):
        super().__init__()
        self.seq = LagSequence(n_in)
        self.gru = nn.GRU(19, hidden[0], num_layers=len(hidden), batch_first=True)
        self.head = nn.Linear(hidden[0], n_out)
        self.shape = f"gru{hidden[0]}x{len(hidden)}({self.seq.n_lags} lags)x{n_out}"

    def set_normalisation(self, x: torch.Tensor) -> None:
        self.seq.set_normalisation(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.gru(self.seq(x))
        return self.head(out[:, -1])


ARCHS: dict[str, type[nn.Module]] = {"mlp": ArmMLP, "conv": LagConv, "gru": LagGRU}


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


class SomeInputs(nn.Module):
    """A network that reads only the input columns ``cols`` (one Gather in the graph): a member trained without
    context inputs inside an ensemble whose layout has them (:mod:`armnet.features` context columns)."""

    def __init__(self, net: nn.Module, cols):
        super().__init__()
        self.net = net
        self.register_buffer("cols", torch.tensor([int(c) for c in cols]))
        self.shape = f"{net.shape}({len(cols)} columns)"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:, self.cols])
