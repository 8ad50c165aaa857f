"""The CQL family's critics evaluated together: every action a state meets, in one pass a critic.

d3rlpy keeps each critic as its own module (``ContinuousMeanQFunction`` over a
``VectorEncoderWithAction`` MLP) and evaluates each once per group of actions.
:class:`CriticEnsemble` reads the same parameters (nothing is copied out of the modules, so
saving, loading and the optimisers are d3rlpy's) and evaluates each critic on every action a
state is paired with in one pass. The first layer is split into its state and action columns,
``W [s; a] + b = (W_s s + b) + W_a a``, so the state's part is computed once per state however
many actions it meets.
"""

from __future__ import annotations

import torch
from d3rlpy.models.torch import ContinuousMeanQFunction, VectorEncoderWithAction
from torch import nn
from torch.nn import functional


def _linear_layers(q_func: nn.Module) -> list[nn.Linear]:
    """The Linear layers of one d3rlpy critic, first to last, or a ValueError naming what differs."""
    if not isinstance(q_func, ContinuousMeanQFunction):
        raise ValueError(f"the fused update takes mean Q-functions, not {type(q_func).__name__}")
    encoder = q_func.encoder
    if not isinstance(encoder, VectorEncoderWithAction) or getattr(encoder, "_discrete_action", False):
        raise ValueError(f"the fused update takes vector encoders with actions, not {type(encoder).__name__}")
    layers: list[nn.Linear] = []
    modules = list(encoder._layers)
    for i, module in enumerate(modules):
        if isinstance(module, nn.Linear):
            layers.append(module)
        elif not (isinstance(module, nn.ReLU) and i > 0 and isinstance(modules[i - 1], nn.Linear)):
            raise ValueError(
                f"the fused update takes Linear-ReLU encoders; this one has {type(module).__name__}"
            )
    if len(modules) != 2 * len(layers):
        raise ValueError("the fused update takes encoders with a ReLU after every Linear layer")
    layers.append(q_func._fc)
    return layers


class CriticEnsemble:
    """Every critic of ``q_funcs`` on a batch of states, each paired with K actions.

    Gradients flow to the critics' own parameters (or, with ``frozen=True``, to the actions
    only: the actor's loss needs no gradient of the critics' weights).
    """

    def __init__(self, q_funcs: nn.ModuleList, observation_size: int, *, compiled: bool = False) -> None:
        self._layers = [_linear_layers(q) for q in q_funcs]
        depths = {len(layers) for layers in self._layers}
        if len(depths) != 1:
            raise ValueError("the critics of an ensemble must have the same layers")
        self._obs = observation_size
        # torch.compile of the pass (``update="fused-compiled"``): one graph a shape of the
        # batch and actions, compiled on first use; the same products, its element-wise work fused
        self._forward = torch.compile(_forward, dynamic=False, fullgraph=True) if compiled else _forward

    def __len__(self) -> int:
        return len(self._layers)

    def values(self, obs: torch.Tensor, actions: torch.Tensor, *, frozen: bool = False) -> torch.Tensor:
        """Q of every critic at ``(obs[b], actions[b, k])``: ``[E, B, K]`` for ``obs [B, S]``,
        ``actions [B, K, A]``.

        One critic at a time: on one CPU core a batched product of both critics runs no faster
        than two plain ones, and MKL's plain products of about a thousand rows are its fastest.
        """
        batch, k, action_size = actions.shape
        params: list[list[tuple[torch.Tensor, torch.Tensor]]] = [
            [(layer.weight, layer.bias) for layer in layers] for layers in self._layers
        ]
        if frozen:
            params = [[(w.detach(), b.detach()) for w, b in critic] for critic in params]
        flat = actions.reshape(batch * k, action_size)
        return self._forward(obs, flat, batch=batch, k=k, obs_size=self._obs, params=params)


def _forward(
    obs: torch.Tensor,
    flat_actions: torch.Tensor,
    *,
    batch: int,
    k: int,
    obs_size: int,
    params: list[list[tuple[torch.Tensor, torch.Tensor]]],
) -> torch.Tensor:
    """Each critic's Q at every (state, action) pair: ``[E, B, K]`` (see :meth:`CriticEnsemble.values`)."""
    out = []
    for critic in params:
        (w_first, b_first), *middle, (w_last, b_last) = critic
        state_part = functional.linear(obs, w_first[:, :obs_size], b_first)  # [B, H], once a state
        hidden = functional.linear(flat_actions, w_first[:, obs_size:]).view(batch, k, -1)
        hidden = torch.add(hidden, state_part[:, None, :]).relu_().view(batch * k, -1)
        for weight, bias in middle:
            hidden = functional.linear(hidden, weight, bias).relu_()
        out.append(functional.linear(hidden, w_last, b_last).view(batch, k))
    return torch.stack(out)
