"""The Q-network: the paper's MLP (the flattened grid in, tanh hidden layers, a Q-value per action
out), and :class:`StackedQ`, K such networks stored as stacked tensors so that K independent
learners are evaluated and updated by one batched call (``torch.baddbmm``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .config import DQNConfig


class DuelingCombine(nn.Module):
    """The dueling head's last step: the final layer's outputs are A advantages and one value."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return dueling_q(x)


def dueling_q(x: torch.Tensor) -> torch.Tensor:
    advantages, value = x[..., :-1], x[..., -1:]
    return value + advantages - advantages.mean(dim=-1, keepdim=True)


def q_network(n_inputs: int, n_actions: int, hidden_sizes=(128, 128, 128), dueling: bool = False) -> nn.Sequential:
    """The paper's MLP: the flattened grid in, tanh hidden layers, one Q-value per action out.
    One learner's network, as evaluation and the model file hold it. ``dueling``: the last layer
    has one more output, the state's value, and Q = V + A - mean(A) (its two heads share the trunk)."""
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        layers += [nn.Linear(n_inputs, width), nn.Tanh()]
        n_inputs = width
    layers.append(nn.Linear(n_inputs, n_actions + int(dueling)))
    if dueling:
        layers.append(DuelingCombine())
    return nn.Sequential(*layers)


class StackedQ:
    """K copies of :func:`q_network`, weights ``(K, in, out)`` and biases ``(K, 1, out)`` per layer,
    evaluated for all learners at once with ``torch.baddbmm``; learner k only ever touches slice k."""

    def __init__(self, weights: list[torch.Tensor], biases: list[torch.Tensor], dueling: bool = False):
        self.weights = [w.detach().clone().requires_grad_(True) for w in weights]
        self.biases = [b.detach().clone().requires_grad_(True) for b in biases]
        self.dueling = dueling

    @classmethod
    def from_networks(cls, nets: Sequence[nn.Sequential]) -> StackedQ:
        linears = [[m for m in net if isinstance(m, nn.Linear)] for net in nets]
        weights = [torch.stack([layers[i].weight.detach().T for layers in linears]) for i in range(len(linears[0]))]
        biases = [torch.stack([layers[i].bias.detach()[None] for layers in linears]) for i in range(len(linears[0]))]
        return cls(weights, biases, dueling=isinstance(nets[0][-1], DuelingCombine))

    @property
    def parameters(self) -> list[torch.Tensor]:
        return self.weights + self.biases

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """(K, B, inputs) -> (K, B, actions)."""
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.tanh(x)
        return dueling_q(x) if self.dueling else x

    def state_dict(self, k: int) -> dict[str, torch.Tensor]:
        """Learner k's weights in :func:`q_network`'s layout (``"0.weight"`` is (out, in))."""
        out = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            out[f"{2 * i}.weight"] = w[k].detach().T.contiguous()
            out[f"{2 * i}.bias"] = b[k, 0].detach().clone()
        return out

    def load_state_dict(self, k: int, tensors: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                w[k] = tensors[f"{2 * i}.weight"].T
                b[k, 0] = tensors[f"{2 * i}.bias"]

    def copy_from(self, other: StackedQ) -> None:
        with torch.no_grad():
            for mine, theirs in zip(self.parameters, other.parameters, strict=True):
                mine.copy_(theirs)

    def keep(self, rows: list[int]) -> StackedQ:
        """The learners ``rows`` only, as a new stack."""
        return StackedQ([w[rows] for w in self.weights], [b[rows] for b in self.biases], self.dueling)

    def blend_from(self, other: StackedQ, tau: float) -> None:
        """Polyak averaging: self <- tau * other + (1 - tau) * self."""
        with torch.no_grad():
            torch._foreach_lerp_(self.parameters, other.parameters, tau)


def fresh_networks(cfgs: Sequence[DQNConfig]) -> list[nn.Sequential]:
    """Each learner's initial network, seeded by ``torch.manual_seed(seed)`` as a single-seed run is."""
    nets = []
    for cfg in cfgs:
        torch.manual_seed(cfg.seed)
        nets.append(q_network(cfg.obs_size, cfg.n_actions, cfg.hidden_sizes, cfg.dueling))
    return nets


def network_shapes(cfg: DQNConfig) -> dict[str, tuple[int, ...]]:
    """The tensor shapes of :func:`q_network` for ``cfg``, computed without building it."""
    sizes = [cfg.obs_size, *cfg.hidden_sizes, cfg.n_actions + int(cfg.dueling)]
    shapes = {}
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        shapes[f"{2 * i}.weight"], shapes[f"{2 * i}.bias"] = (b, a), (b,)
    return shapes
