"""Several seeds of one network trained at once, as one batched model (``train.fit_seeds``).

A network 64-256 wide on batches of 50-256 rows cannot fill a CPU core: most of a step is
Python and kernel-launch overhead. K networks of the same shape, one per seed, trained together
cost far less than K runs, and each seed's run stays the one ``fit`` would have made:

- ``stack_networks``: one network of the shared protocol, ``net(obs, x, t)`` on ``K * B`` rows,
  in which rows ``k*B .. (k+1)*B - 1`` go through network k's weights: each linear layer K
  matmuls, one per weight matrix, each layer norm with its K affines. The network's
  own ``forward`` runs unchanged, with as many Python-side operations as one network has, which
  is where the time of a small network goes. (``torch.vmap`` over ``functional_call`` does the
  same for any network, but its own overhead made 3 seeds cost what 3 runs do.)
- ``SeedDraws``: the objective draws its noise once for the ``K * B`` rows, from a placeholder
  generator; this ``TorchFunctionMode`` replaces every such draw (``torch.randn``,
  ``torch.rand``) by K draws of ``B`` rows from the K seeds' own generators, concatenated along
  the batch dimension. Seed k's rows get the numbers its own ``fit`` would draw, in the same
  order, since each generator sees only its own seed's draws.
- the objective's ``loss`` returns per-sample losses ``(K * B,)`` (its contract,
  ``toyexp.gcp.objectives``); ``train.fit_seeds`` views them as ``(K, B)`` and takes each seed's
  mean, so the loss is the vector of the K seeds' losses and its sum's gradient is each seed's.

Adam, AdamW (``foreach``), the EMA and the learning-rate schedule are elementwise, and each
seed's slice of a batched matmul, layer norm or reduction is computed as it would be alone, so
stacking changes nothing; gradient clipping is applied per seed (``clip_per_seed``). ``fit``
itself trains a network that stacks as a stack of one, so that one seed alone and among K is
bit for bit the same run (``tests/test_batched.py``).
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.overrides import TorchFunctionMode

RANDOM_DRAWS = (torch.randn, torch.rand)


class StackedLinear(nn.Module):
    """K ``nn.Linear`` layers of one shape as one: rows ``k*B .. (k+1)*B - 1`` of the input go
    through layer k."""

    def __init__(self, layers: list[nn.Linear]) -> None:
        super().__init__()
        self.k = len(layers)
        self.weight = nn.Parameter(torch.stack([m.weight.detach() for m in layers]))  # (K, out, in)
        bias = [
            m.bias.detach() if m.bias is not None else torch.zeros(m.out_features) for m in layers
        ]
        self.bias = nn.Parameter(torch.stack(bias))  # (K, out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # One ``linear`` (addmm) per network, not one ``baddbmm``: the batched kernel picks its
        # algorithm by K and shape (a 1-wide output, say), so a seed's rows would not be
        # computed as they are alone; per network they are, bit for bit.
        xk = x.reshape(self.k, x.shape[0] // self.k, x.shape[1])
        return torch.cat([nn.functional.linear(xk[k], self.weight[k], self.bias[k])
                          for k in range(self.k)])  # fmt: skip


class StackedLayerNorm(nn.Module):
    """K ``nn.LayerNorm`` over the last dimension, each with its own affine, by row block."""

    def __init__(self, norms: list[nn.LayerNorm]) -> None:
        super().__init__()
        self.k, self.shape, self.eps = len(norms), norms[0].normalized_shape, norms[0].eps
        self.weight = nn.Parameter(torch.stack([m.weight.detach() for m in norms]))
        self.bias = nn.Parameter(torch.stack([m.bias.detach() for m in norms]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = nn.functional.layer_norm(x, self.shape, None, None, self.eps)
        yk = y.reshape(self.k, x.shape[0] // self.k, *x.shape[1:])
        return (yk * self.weight[:, None] + self.bias[:, None]).reshape(x.shape)


STACKED = {nn.Linear: StackedLinear, nn.LayerNorm: StackedLayerNorm}


def can_stack(net: nn.Module) -> bool:
    """Whether ``stack_networks`` takes ``net``: every module with parameters of its own is one
    of ``STACKED`` and no dropout is active."""
    for module in net.modules():
        if isinstance(module, nn.Dropout) and module.p > 0:
            return False
        if type(module) not in STACKED and any(True for _ in module.parameters(recurse=False)):
            return False
    return True


def stack_networks(nets: list[nn.Module]) -> nn.Module:
    """One network doing the work of K of one architecture: a copy of ``nets[0]`` whose every
    ``nn.Linear`` and ``nn.LayerNorm`` is replaced by its stacked version over the K networks.
    Its ``forward`` is the original one, run on ``K * B`` rows: it serves any network whose other
    operations act row by row (``ConditionalMLP``: activations, concatenations and FiLM along
    the feature dimension). ``TypeError`` for a layer with parameters of another kind."""
    model = copy.deepcopy(nets[0])
    for name, module in nets[0].named_modules():
        if isinstance(module, nn.Dropout) and module.p > 0:
            raise TypeError(f"cannot stack {name}: dropout masks come from the global generator, "
                            "not one per seed")  # fmt: skip
        if type(module) in STACKED:
            stacked = STACKED[type(module)]([net.get_submodule(name) for net in nets])
            parent, _, child = name.rpartition(".")
            setattr(model.get_submodule(parent), child, stacked)
        elif any(True for _ in module.parameters(recurse=False)):
            kinds = ", ".join(t.__name__ for t in STACKED)
            raise TypeError(f"cannot stack {type(module).__name__} ({name}); stackable: {kinds}")
    return model


@torch.no_grad()
def unstack_into(model: nn.Module, nets: list[nn.Module]) -> None:
    """Copy each of the K networks' weights back out of ``stack_networks``' model."""
    for name, module in model.named_modules():
        if isinstance(module, tuple(STACKED.values())):
            for k, net in enumerate(nets):
                layer = net.get_submodule(name)
                layer.weight.copy_(module.weight[k])
                if layer.bias is not None:
                    layer.bias.copy_(module.bias[k])


class SeedDraws(TorchFunctionMode):
    """Within it, ``torch.randn`` / ``torch.rand`` with ``generator=placeholder`` over ``K * B``
    rows draw ``B`` rows from each of ``generators`` in turn, concatenated along the dimension
    of size ``K * B`` (the batch: dimension 0, or 1 for a ``(2, B)`` pair of times)."""

    def __init__(self, placeholder: torch.Generator, generators: list[torch.Generator], b: int):
        super().__init__()
        self.placeholder, self.generators, self.b = placeholder, generators, b

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if kwargs.get("generator") is not self.placeholder:
            return func(*args, **kwargs)
        if func not in RANDOM_DRAWS:
            raise NotImplementedError(f"fit_seeds cannot split {func.__name__} by seed")
        shape = tuple(args[0]) if len(args) == 1 and not isinstance(args[0], int) else args
        rows = self.b * len(self.generators)
        dims = [d for d, n in enumerate(shape) if n == rows]
        if len(dims) != 1:
            raise NotImplementedError(f"a draw of shape {shape} has no single batch dimension")
        per_seed = [*shape[: dims[0]], self.b, *shape[dims[0] + 1 :]]
        draws = [func(per_seed, **(kwargs | {"generator": g})) for g in self.generators]
        return torch.cat(draws, dim=dims[0])


def clip_per_seed(params: list[torch.Tensor], max_norm: float) -> None:
    """``torch.nn.utils.clip_grad_norm_`` for each seed's slice of stacked ``params``."""
    grads = [p.grad for p in params if p.grad is not None]
    k = grads[0].shape[0]
    # seed by seed, as ``clip_grad_norm_`` does one network's: a reduction over the K seeds'
    # slices at once would round each seed's norm by K
    norms = torch.stack([torch.nn.utils.get_total_norm([g[j] for g in grads]) for j in range(k)])
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(k, *([1] * (g.dim() - 1))))
