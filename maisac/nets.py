"""Networks and gradient-step pieces every learner shares (SAC, DDPG, PPO, CMA-ES).

Learner layer, shared: it imports no learner, no training loop, no physics or environment module.

- builders: `mlp` (a Linear-ReLU stack), `EnsembleMLP` (E stacks of one shape as one batched
  matmul per layer), `DeterministicActor` (tanh(mlp(s)): DDPG's policy, CMA-ES's searched network);
- densities: `gaussian_log_density`, the diagonal Gaussian's log-density from the standardised
  sample (SAC's squashed policy and PPO's Gaussian both call it);
- a gradient step's guards and updates: `check_finite` / `NonFiniteError` (the NaN guard before
  every optimiser step), `frozen` (a network's weights excluded from a backward pass),
  `polyak_update` (target networks), `fused_adam`, `flat_float64` (a learner's
  ``parameters_vector``).

Shapes: ``B`` batch, ``E`` ensemble members, ``A`` action size.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator

import torch
from torch import Tensor, nn

__all__ = [
    "mlp",
    "EnsembleMLP",
    "DeterministicActor",
    "gaussian_log_density",
    "NonFiniteError",
    "check_finite",
    "frozen",
    "polyak_update",
    "fused_adam",
    "flat_float64",
]


# ----------------------------------------------------------------------------- builders
def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int | None) -> nn.Sequential:
    """Linear-ReLU stack: in_dim -> hidden[0] -> ... -> hidden[-1] (-> out_dim, no activation).

    With ``out_dim=None`` the stack ends with the last hidden ReLU (a trunk for several heads).
    """
    layers: list[nn.Module] = []
    widths = (in_dim, *hidden)
    for w_in, w_out in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(w_in, w_out), nn.ReLU()]
    if out_dim is not None:
        layers.append(nn.Linear(widths[-1], out_dim))
    return nn.Sequential(*layers)


class EnsembleMLP(nn.Module):
    """E independent MLPs of one shape evaluated together: one ``baddbmm`` per layer.

    Built from E `mlp` networks (so it starts from exactly their weights) whose Linear layers are
    stacked: weight [E, in, out] (transposed from nn.Linear's [out, in]), bias [E, 1, out].

    Inputs
        x : [B, in] (the same input for every member) or [E, B, in]
    Returns
        [E, B, out]
    """

    def __init__(self, members: list[nn.Sequential]) -> None:
        super().__init__()
        self.n_members = len(members)
        linears = [[m for m in net if isinstance(m, nn.Linear)] for net in members]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for layer in zip(*linears, strict=True):
            w = torch.stack([lin.weight.detach().T for lin in layer]).contiguous()
            b = torch.stack([lin.bias.detach()[None, :] for lin in layer]).contiguous()
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() == 2:
            x = x.expand(self.n_members, *x.shape)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu(x)
        return x


class DeterministicActor(nn.Module):
    """mu(s) = tanh(mlp(s)) in (-1, 1)^A: [B, O] -> [B, A]. DDPG's policy mu_phi; CMA-ES searches
    the weights of one."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, act_dim)

    def forward(self, obs: Tensor) -> Tensor:
        return torch.tanh(self.net(obs))


# ----------------------------------------------------------------------------- densities
def gaussian_log_density(z: Tensor, log_std: Tensor) -> Tensor:
    """log N(u; mu, diag(sigma^2)) summed over the last (action) axis, from the standardised
    sample z = (u - mu) / sigma and log sigma:

        log N = sum_i (-z_i^2 / 2 - log sigma_i - log(2 pi) / 2)

    SAC passes its reparameterisation noise eps (which is z exactly), PPO (u - mu) / sigma.
    Inputs: [..., A] each; Returns [...].
    """
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)


# ----------------------------------------------------------------------------- gradient steps
class NonFiniteError(FloatingPointError):
    """A loss (or another training quantity) became NaN or infinite; ``name`` says which."""

    def __init__(self, name: str, value: float) -> None:
        super().__init__(f"{name} is {value} (not finite)")
        self.name = name
        self.value = value


def check_finite(name: str, value: Tensor) -> None:
    """Raise `NonFiniteError` naming ``name`` if the scalar ``value`` is NaN or infinite.

    Called before every optimiser step, so a bad loss is never applied to the weights.
    """
    if not bool(torch.isfinite(value)):
        raise NonFiniteError(name, float(value.detach()))


@contextlib.contextmanager
def frozen(net: nn.Module) -> Iterator[nn.Module]:
    """``net``'s weights need no gradient inside the block (and do again after it, whatever
    happens): an actor's loss backpropagates through the critic into the actor only, and skipping
    the critic's weight gradients saves a third of that backward."""
    net.requires_grad_(False)
    try:
        yield net
    finally:
        net.requires_grad_(True)


@torch.no_grad()
def polyak_update(params: Iterable[Tensor], target_params: Iterable[Tensor], tau: float) -> None:
    """Target networks: theta' <- tau theta + (1 - tau) theta' (Algorithm 2, last line)."""
    params, target_params = list(params), list(target_params)
    if len(params) != len(target_params):
        raise ValueError("polyak_update: networks of different structure")
    torch._foreach_lerp_(target_params, params, tau)  # one fused call for all tensors


def fused_adam(params: Iterable[Tensor], lr: float, device: torch.device) -> torch.optim.Adam:
    """Adam, as one fused kernel per step where torch has one (CPU, CUDA): the same update rule,
    faster."""
    return torch.optim.Adam(params, lr=lr, fused=device.type in ("cpu", "cuda"))


def flat_float64(tensors: Iterable[Tensor]) -> Tensor:
    """The values of ``tensors`` as one flat float64 CPU vector (a learner's
    ``parameters_vector``: compared bit for bit by the determinism and resume tests)."""
    return torch.cat([t.detach().reshape(-1).double().cpu() for t in tensors])
