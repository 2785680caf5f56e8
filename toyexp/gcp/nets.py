"""The shared conditional network: ``net(obs, x, t) -> (B, *act_shape)``.

Every objective calls the same network with an observation, an action-shaped input ``x`` (noise,
an interpolant, a first-pass output or zeros) and a time ``t`` in [0, 1]. What the output means
(a velocity for flow, an action for everything else) is the objective's business.

``ConditionalMLP`` follows the paper's MLP backbone (appendix "Architecture Design"): the
flattened action input and the observation enter at the bottom, then residual blocks of
LayerNorm -> Linear -> GELU (tanh approximation) -> Linear, orthogonal initialisation, and each
block's output modulated by FiLM from the observation and time embeddings (``cond="film"``).
``cond="concat"`` instead concatenates ``[x, obs, time embedding]`` at the input and has no FiLM,
the other conditioning of the paper's toy experiments.

Why the observation also enters at the bottom under FiLM: with FiLM alone, an objective that
feeds a constant action input (regression, SF, the first pass of every two-pass policy) starts
from a zero residual stream that FiLM can only shift, and fits even a smooth function of o
tens of times more slowly than flow, whose action input varies. Measured with a FiLM-only
version of this network on sin(1/x) after 1000 steps: regression's smooth-band MSE far above
flow's; with the observation at the bottom regression fits the smooth band as flow does
(``toyexp/results/steps_sin/``). That would hand the GCPs an advantage of optimisation speed,
the architectural confound the paper's controlled comparison removes.

The paper's control models are ~20M parameters; the defaults here are small enough to train in
seconds on a CPU.
"""

import math
from collections.abc import Sequence

import torch
from torch import nn

CONDITIONINGS = ("film", "concat")


def check_inputs(obs, x, t, obs_dim: int, act_shape: tuple[int, ...]) -> int:
    """The batch size B, after ``ValueError`` unless ``obs (B, obs_dim)``, ``x (B, *act_shape)``
    and ``t (B,)`` (the network protocol every network here checks at its door)."""
    batch = obs.shape[0]
    if obs.dim() != 2 or obs.shape[1] != obs_dim:
        raise ValueError(f"obs must be (B, {obs_dim}), got {tuple(obs.shape)}")
    if tuple(x.shape) != (batch, *act_shape):
        expected = (batch, *act_shape)
        raise ValueError(f"x must be {expected} (B, *act_shape), got {tuple(x.shape)}")
    if tuple(t.shape) != (batch,):
        raise ValueError(f"t must be ({batch},), got {tuple(t.shape)}")
    return batch


class SinusoidalTime(nn.Module):
    """``t (B,) -> (B, dim)``: sines and cosines of ``2 pi f t`` for ``dim/2`` geometric f in
    [1, 128], then a small MLP. ``t`` lives in [0, 1]; 0 and the two-pass objectives' t* = 0.9 map
    to clearly distinct features."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"time embedding dim must be even, got {dim}")
        freqs = torch.exp(torch.linspace(0.0, math.log(128.0), dim // 2))
        self.register_buffer("freqs", 2 * math.pi * freqs, persistent=False)
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.GELU(approximate="tanh"))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        angles = t[:, None] * self.freqs[None, :]
        return self.mlp(torch.cat([angles.sin(), angles.cos()], dim=1))


class ResidualBlock(nn.Module):
    """``h + FiLM(Linear(Dropout(GELU(Linear(LayerNorm(h))))))``; FiLM is skipped when
    ``cond_dim=0``. The inner width is ``expansion * hidden`` (1 here by default; the authors'
    Push-T MLP uses 4) and dropout acts in training only (0 by default: no layer at all)."""

    def __init__(
        self, hidden: int, cond_dim: int, expansion: int = 1, dropout: float = 0.0
    ) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(hidden)
        self.fc1 = nn.Linear(hidden, expansion * hidden)
        self.fc2 = nn.Linear(expansion * hidden, hidden)
        self.act = nn.GELU(approximate="tanh")
        self.drop = nn.Dropout(dropout) if dropout else None
        self.film = nn.Linear(cond_dim, 2 * hidden) if cond_dim else None

    def forward(self, h: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        y = self.act(self.fc1(self.norm(h)))
        y = self.fc2(self.drop(y) if self.drop is not None else y)
        if self.film is not None:
            scale, shift = self.film(cond).chunk(2, dim=1)
            y = y * (1 + scale) + shift
        return h + y


class ConditionalMLP(nn.Module):
    """A residual MLP conditioned on an observation and a time.

    Args:
        obs_dim: observation size (histories are flattened by the caller).
        act_shape: action shape, an int or a tuple such as ``(16, 2)`` for a 16-step chunk.
        hidden: width of the residual stream.
        depth: number of residual blocks.
        cond: ``"film"`` (``[x, obs]`` at the input; observation and time modulate every
            block) or ``"concat"`` (``[x, obs, time embedding]`` at the input, no FiLM).
        time_dim: size of the sinusoidal time embedding.
        expansion: inner width of each block as a multiple of ``hidden``.
        dropout: dropout probability inside each block (training only; its masks come from
            the global torch generator, seeded by the caller with ``torch.manual_seed``).

    Shapes: ``obs (B, obs_dim)``, ``x (B, *act_shape)``, ``t (B,)`` -> ``(B, *act_shape)``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_shape: int | Sequence[int],
        *,
        hidden: int = 128,
        depth: int = 3,
        cond: str = "film",
        time_dim: int = 32,
        expansion: int = 1,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if cond not in CONDITIONINGS:
            raise ValueError(f"unknown cond {cond!r}; valid: {', '.join(CONDITIONINGS)}")
        self.obs_dim = obs_dim
        self.act_shape = (act_shape,) if isinstance(act_shape, int) else tuple(act_shape)
        self.cond = cond
        act_dim = math.prod(self.act_shape)
        self.time = SinusoidalTime(time_dim)
        if cond == "film":
            self.obs_embed = nn.Sequential(nn.Linear(obs_dim, hidden), nn.GELU(approximate="tanh"))
            self.inp = nn.Linear(act_dim + obs_dim, hidden)
            cond_dim = hidden + time_dim
        else:
            self.obs_embed = None
            self.inp = nn.Linear(act_dim + obs_dim + time_dim, hidden)
            cond_dim = 0
        self.blocks = nn.ModuleList(
            ResidualBlock(hidden, cond_dim, expansion, dropout) for _ in range(depth)
        )
        self.out_norm = nn.LayerNorm(hidden)
        self.out = nn.Linear(hidden, act_dim)
        for module in self.modules():
            if isinstance(module, nn.Linear):
                nn.init.orthogonal_(module.weight)
                nn.init.zeros_(module.bias)

    def forward(self, obs: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        batch = check_inputs(obs, x, t, self.obs_dim, self.act_shape)
        temb = self.time(t)
        if self.cond == "film":
            h = self.inp(torch.cat([x.flatten(1), obs], dim=1))
            cond = torch.cat([self.obs_embed(obs), temb], dim=1)
        else:
            h = self.inp(torch.cat([x.flatten(1), obs, temb], dim=1))
            cond = None
        for block in self.blocks:
            h = block(h, cond)
        return self.out(self.out_norm(h)).view(batch, *self.act_shape)


class _ConvFiLMBlock(nn.Module):
    """Two ``Conv1d -> GroupNorm -> GELU`` layers over the horizon, FiLM from ``cond`` between
    them, and a residual connection (a 1x1 convolution when the channel count changes)."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel: int = 5) -> None:
        super().__init__()
        groups = math.gcd(8, c_out)
        self.conv1 = nn.Sequential(
            nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, c_out),
            nn.GELU(approximate="tanh"),
        )
        self.conv2 = nn.Sequential(
            nn.Conv1d(c_out, c_out, kernel, padding=kernel // 2),
            nn.GroupNorm(groups, c_out),
            nn.GELU(approximate="tanh"),
        )
        self.film = nn.Linear(cond_dim, 2 * c_out)
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, h: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        y = self.conv1(h)
        scale, shift = self.film(cond).unsqueeze(-1).chunk(2, dim=1)
        return self.conv2(y * (1 + scale) + shift) + self.skip(h)


class TemporalUNet(nn.Module):
    """A small 1-D convolutional U-Net over an action chunk, FiLM-conditioned (Diffusion Policy's
    ``ConditionalUnet1D`` design, reduced): its bias is that neighbouring actions of a chunk
    are related, which an MLP over the flattened chunk has to learn.

    The chunk ``x (B, H, A)`` is read as ``A`` channels over ``H`` time steps. ``depth`` levels
    each halve the horizon (so ``H`` must be divisible by ``2**depth``) and double the channels
    from ``hidden``; one block at the bottom, then the mirror image with skip connections
    (``depth = 0``: that one block alone, at full resolution, for chunks as short as 1). Every
    block is modulated by FiLM from ``[obs embedding, time embedding]``. As in
    ``ConditionalMLP``, the observation also enters at the bottom, as a learned ``(hidden, H)``
    feature map added to the input convolution: with a constant ``x`` (regression, the first
    pass of two-pass policies) a convolution alone would see a signal that is constant along
    the horizon, and FiLM's per-channel shifts cannot make it vary in time.

    Shapes: ``obs (B, obs_dim)``, ``x (B, H, A)``, ``t (B,)`` -> ``(B, H, A)``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_shape: Sequence[int],
        *,
        hidden: int = 32,
        depth: int = 2,
        time_dim: int = 32,
        expansion: int = 1,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if isinstance(act_shape, int) or len(act_shape) != 2:
            raise ValueError(f"TemporalUNet needs act_shape (H, A), got {act_shape!r}")
        horizon, act_dim = act_shape
        if depth < 0 or horizon % 2**depth:
            raise ValueError(f"horizon {horizon} must be divisible by 2**depth = {2**depth}")
        self.obs_dim, self.act_shape = obs_dim, (horizon, act_dim)
        self.time = SinusoidalTime(time_dim)
        self.obs_embed = nn.Sequential(nn.Linear(obs_dim, hidden), nn.GELU(approximate="tanh"))
        cond_dim = hidden + time_dim
        self.inp = nn.Conv1d(act_dim, hidden, 5, padding=2)
        self.obs_map = nn.Linear(obs_dim, hidden * horizon)
        widths = [hidden * 2**level for level in range(depth + 1)]
        self.down = nn.ModuleList(
            _ConvFiLMBlock(widths[i], widths[i + 1], cond_dim) for i in range(depth)
        )
        self.pool = nn.ModuleList(
            nn.Conv1d(widths[i + 1], widths[i + 1], 3, stride=2, padding=1) for i in range(depth)
        )
        self.mid = _ConvFiLMBlock(widths[-1], widths[-1], cond_dim)
        self.unpool = nn.ModuleList(
            nn.ConvTranspose1d(widths[i + 1], widths[i + 1], 4, stride=2, padding=1)
            for i in range(depth)
        )
        self.up = nn.ModuleList(
            _ConvFiLMBlock(2 * widths[i + 1], widths[i], cond_dim) for i in range(depth)
        )
        self.out = nn.Conv1d(hidden, act_dim, 1)

    def forward(self, obs: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        batch = check_inputs(obs, x, t, self.obs_dim, self.act_shape)
        cond = torch.cat([self.obs_embed(obs), self.time(t)], dim=1)
        h = self.inp(x.transpose(1, 2)) + self.obs_map(obs).view(batch, -1, self.act_shape[0])
        skips = []
        for block, pool in zip(self.down, self.pool, strict=True):
            h = block(h, cond)
            skips.append(h)
            h = pool(h)
        h = self.mid(h, cond)
        for i in reversed(range(len(self.up))):
            h = self.up[i](torch.cat([self.unpool[i](h), skips[i]], dim=1), cond)
        return self.out(h).transpose(1, 2)
