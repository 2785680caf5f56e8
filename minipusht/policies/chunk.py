"""Chunked policies on Push-T: any toyexp objective behind one observation/action wrapper.

The setting is Diffusion Policy's for Push-T: the policy sees the last ``n_obs = 2``
observations (flattened), predicts a chunk of ``horizon = 16`` future actions, and the first
``n_action = 8`` of them are executed before it is queried again. Observations are computed from
the env's state ``[agent x, y, block x, y, angle]``: by default in the block's frame (``"block"``,
6 numbers: the agent and the goal pose as seen from the block), or the T's 8 corners plus the
agent position (``"keypoints"``, 18 numbers, as in Diffusion Policy's low-dimensional Push-T),
or the raw state (``"state"``). Actions are PD targets, by default in the block's frame at the
time of the prediction (``action_frame``). Observations and actions are scaled to [-1, 1] per
dimension with the training data's min and max. The defaults of ``TrainConfig`` are the outcome
of the training-recipe search (``minipusht/studies/recipe.py``; its results README section says
why).

Training samples: at every step ``t`` of every demonstration, obs = features of states
``t-1, t`` (the first is repeated at ``t = 0``) and act = actions ``t .. t+15`` (the last
action of the episode is repeated past its end).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, asdict, dataclass, field, fields

import numpy as np
import torch

from minipusht.env import GOAL_POSE, T_CORNERS
from toyexp.gcp import objectives
from toyexp.gcp.nets import CONDITIONINGS, ConditionalMLP, TemporalUNet
from toyexp.gcp.objectives._common import NORMS
from toyexp.gcp.objectives.flow import TIME_SAMPLINGS
from toyexp.gcp.train import OptimConfig, option

OBS_FEATURES = ("keypoints", "state", "block")
FEATURE_DIMS = {"keypoints": 18, "state": 5, "block": 6}
# "absolute": actions are PD targets in pixels; "relative": targets minus the agent's current
# position; "block": targets in the block's frame at the time of the prediction.
ACTION_FRAMES = ("absolute", "relative", "block")
ARCHS = ("mlp", "unet")  # toyexp.gcp.nets.ConditionalMLP, toyexp.gcp.nets.TemporalUNet


# The fields of the first shipped checkpoints: always in the cache key. A field added since is
# left out of the key at the value every run had before it existed (``before`` in its metadata,
# else its default), so that adding a field with a default changes no checkpoint's key; a
# stored config that lacks it gets that value (``TrainConfig.from_dict``).
FIRST_FIELDS = ("objective", "variant", "loss", "obs", "n_obs", "horizon", "hidden", "depth",
                "cond", "steps", "batch_size", "lr", "ema", "action_frame", "labels")  # fmt: skip

# ``python -m minipusht train --preset paper``: the authors' Push-T recipe (their public code's
# optimisation, MLP network and Push-T task configs), for users with a GPU: 21.3M parameters,
# 300k steps of batch 1024 (``python -m minipusht.bench`` measures a step here). The decay after
# the warm-up is taken as cosine. Their loss convention comes with it: the error averaged over
# the chunk's horizon (``loss_reduction="horizon_mean"``), times their Push-T ``loss_scale`` 0.1,
# before their gradient clipping at norm 10. Their data are 206 human demonstrations; ours are
# the scripted expert's. Fields not named keep TrainConfig's defaults; flags given beside the
# preset win.
PRESETS = {
    "paper": {
        "arch": "mlp", "hidden": 512, "depth": 8, "expansion": 4, "dropout": 0.1,
        "cond": "film", "obs": "state", "action_frame": "absolute", "n_obs": 2,
        "horizon": 16, "batch_size": 1024, "steps": 300_000, "lr": 1e-4,
        "weight_decay": 1e-5, "warmup": 0.2, "lr_schedule": "cosine", "ema": 0.995,
        "ema_warmup": False, "grad_clip": 10.0, "loss_reduction": "horizon_mean",
        "loss_scale": 0.1,
    },
}  # fmt: skip


def _option(help: str, *, before=MISSING, **kwargs) -> dict:
    """``toyexp.gcp.train.option`` plus ``before``: the value runs had before the field existed,
    where it is not the default (see ``FIRST_FIELDS``)."""
    return option(help, **kwargs) | ({} if before is MISSING else {"before": before})


def _redefault(name: str, default, **metadata):
    """The ``OptimConfig`` field ``name`` with another default (its help, type and choices)."""
    return field(
        default=default, metadata=OptimConfig.__dataclass_fields__[name].metadata | metadata
    )


@dataclass(frozen=True)
class TrainConfig(OptimConfig):
    """Everything that determines a trained network (the checkpoint cache key hashes it).

    The optimisation fields are ``toyexp.gcp.train.OptimConfig``'s (this config is one, with
    Push-T's defaults), passed whole to ``fit``; ``device`` is where it trains (not in the key).
    ``variant`` is passed to objectives that have one (their ``VARIANTS``); ``loss`` is the norm
    ("l2"/"l1"). ``arch`` picks the network (``hidden`` is the MLP's width or the U-Net's base
    channels, ``depth`` its blocks or levels); ``time_sampling`` is the law of t in training of
    the objectives that declare ``TIME_SAMPLINGS`` (flow; ignored by the others). Every field's
    help, type and choices are in its metadata: ``python -m minipusht train`` builds one flag per
    field from them (``minipusht.config_options``).

    The loss convention: by default each objective's loss as the paper writes it, the error
    summed over every action of the chunk (``loss_reduction="sum"``, ``loss_scale=1``), so that
    one objective file means one loss on the toy tasks and on Push-T alike. The authors' code
    averages over the horizon and scales the loss (``--preset paper``); with Adam and no
    gradient clipping, as in this recipe, the two differ only through Adam's ``eps``
    (``toyexp.gcp.train`` explains why; the results README measures it on Push-T).
    """

    steps: int = _redefault("steps", 10_000)
    ema: float | None = _redefault("ema", 0.999)
    ema_warmup: bool = _redefault("ema_warmup", True, before=False)
    objective: str = field(
        default="mip",
        metadata=_option(
            "objective: the paper's, or a file in toyexp/gcp/objectives/", type=objectives.argument
        ),  # fmt: skip
    )
    variant: str | None = field(
        default=None, metadata=_option("objective variant (its VARIANTS)", type=str)
    )
    loss: str = field(default="l2", metadata=_option("loss norm", choices=NORMS))
    obs: str = field(default="block", metadata=_option("observation features",
                                                       choices=OBS_FEATURES))  # fmt: skip
    n_obs: int = field(default=2, metadata=_option("observations in the history"))
    horizon: int = field(default=16, metadata=_option("actions per predicted chunk"))
    hidden: int = field(default=16, metadata=_option("MLP width or U-Net base channels"))
    depth: int = field(default=2, metadata=_option("MLP residual blocks or U-Net levels"))
    cond: str = field(default="film", metadata=_option("MLP conditioning", choices=CONDITIONINGS))
    action_frame: str = field(
        default="block", metadata=_option("frame of the actions", choices=ACTION_FRAMES)
    )
    labels: str = field(
        default="actions",
        metadata=_option(
            "training targets (intended: the noisy expert's noise-free actions)",
            choices=("actions", "intended"),
        ),  # fmt: skip
    )
    arch: str = field(default="unet", metadata=_option("network", choices=ARCHS, before="mlp"))
    time_sampling: str = field(
        default="uniform",
        metadata=_option(
            "law of t in training (objectives with TIME_SAMPLINGS: flow)", choices=TIME_SAMPLINGS
        ),  # fmt: skip
    )
    expansion: int = field(
        default=1, metadata=_option("the MLP block's inner width over hidden (the authors': 4)")
    )
    dropout: float = field(
        default=0.0,
        metadata=_option(
            "dropout inside each MLP block, training only (the authors': 0.1)"
        ),  # fmt: skip
    )

    def objective_kwargs(self) -> dict:
        """Keyword arguments of the objective's ``loss`` and ``sample`` beyond the norm."""
        return {} if self.variant is None else {"variant": self.variant}

    def loss_kwargs(self) -> dict:
        """``objective_kwargs`` plus the training-only ones: ``time_sampling`` for an objective
        that declares ``TIME_SAMPLINGS``, when not its default (the first)."""
        out = self.objective_kwargs()
        laws = objectives.declared(objectives.get(self.objective), "TIME_SAMPLINGS")
        if laws and self.time_sampling != laws[0]:
            out["time_sampling"] = self.time_sampling
        return out

    def optim(self) -> OptimConfig:
        """The optimisation part, what ``toyexp.gcp.train.fit`` takes."""
        return OptimConfig.of(self)

    @classmethod
    def unkeyed(cls, f: Field):
        """The value of field ``f`` left out of the cache key (``FIRST_FIELDS``), or
        ``MISSING`` for a field always in it."""
        if f.name in FIRST_FIELDS or not f.metadata.get("key", True):
            return MISSING
        return f.metadata.get("before", f.default)

    @classmethod
    def from_dict(cls, values: dict) -> TrainConfig:
        """The config a checkpoint stored; a field it predates takes the value it was trained
        with (``unkeyed``), not today's default."""
        given = {f.name: values[f.name] for f in fields(cls) if f.name in values}
        before = {f.name: cls.unkeyed(f) for f in fields(cls) if f.name not in values}
        return cls(**{k: v for k, v in before.items() if v is not MISSING} | given)


def features(states: np.ndarray, kind: str = "keypoints") -> np.ndarray:
    """Policy features of env states ``(..., 5)``.

    - ``"keypoints"`` (18): the T's 8 box corners (x, y interleaved) then the agent position, as
      in ``PushTEnv(obs_type="keypoints")``;
    - ``"state"`` (5): the state itself;
    - ``"block"`` (6): the same information in the block's frame: the agent position, then the
      goal pose (origin x, y, cos and sin of the angle) relative to the block.
    """
    if kind == "state":
        return np.asarray(states, dtype=np.float64)
    if kind == "block":
        states = np.asarray(states, dtype=np.float64)
        agent = to_block_frame(states, states[..., :2])
        gx, gy, ga = GOAL_POSE
        goal = to_block_frame(states, np.broadcast_to([gx, gy], states[..., :2].shape))
        rel = ga - states[..., 4:5]
        return np.concatenate([agent, goal, np.cos(rel), np.sin(rel)], axis=-1)
    if kind != "keypoints":
        raise ValueError(f"unknown features {kind!r}; valid: {', '.join(OBS_FEATURES)}")
    states = np.asarray(states, dtype=np.float64)
    c, s = np.cos(states[..., 4:5]), np.sin(states[..., 4:5])
    u, v = T_CORNERS[:, 0], T_CORNERS[:, 1]
    x = states[..., 2:3] + c * u - s * v
    y = states[..., 3:4] + s * u + c * v
    corners = np.stack([x, y], axis=-1).reshape(*states.shape[:-1], 16)
    return np.concatenate([corners, states[..., :2]], axis=-1)


def _block_pose(states: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, ...]:
    """(x, y, cos, sin) of the block pose in ``states (..., 5)``, shaped to broadcast against
    the coordinates of ``points (..., [H,] 2)``."""
    extra = points.ndim - states.ndim
    shape = states.shape[:-1] + (1,) * extra
    a = states[..., 4].reshape(shape)
    return states[..., 2].reshape(shape), states[..., 3].reshape(shape), np.cos(a), np.sin(a)


def to_block_frame(states: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points ``(..., [H,] 2)`` into the frame of the block pose in ``states (..., 5)``."""
    x, y, c, s = _block_pose(states, points)
    dx, dy = points[..., 0] - x, points[..., 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def from_block_frame(states: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Inverse of ``to_block_frame``."""
    x, y, c, s = _block_pose(states, points)
    u, v = points[..., 0], points[..., 1]
    return np.stack([x + c * u - s * v, y + s * u + c * v], axis=-1)


@dataclass
class Normaliser:
    """Per-dimension affine map of [low, high] onto [-1, 1] (constant dimensions pass through)."""

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> Normaliser:
        flat = x.reshape(-1, x.shape[-1])
        return cls(flat.min(0), flat.max(0))

    def _scale(self) -> np.ndarray:
        span = self.high - self.low
        return np.where(span > 1e-6, span / 2, 1.0)

    def encode(self, x: np.ndarray) -> np.ndarray:
        return (x - (self.low + self.high) / 2) / self._scale()

    def decode(self, y: np.ndarray) -> np.ndarray:
        return y * self._scale() + (self.low + self.high) / 2


def chunk_indices(steps: int, n_obs: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of one episode's samples: ``past (steps, n_obs)`` = ``t - n_obs + 1 .. t``
    (oldest first, clipped at 0: the first state repeats) and ``future (steps, horizon)`` =
    ``t .. t + horizon - 1`` (clipped at the end: the last action repeats)."""
    t = np.arange(steps)
    past = np.clip(t[:, None] + np.arange(1 - n_obs, 1)[None, :], 0, steps - 1)
    future = np.clip(t[:, None] + np.arange(horizon)[None, :], 0, steps - 1)
    return past, future


def demo_steps(ds, n_obs: int, horizon: int, labels: str = "actions") -> dict[str, np.ndarray]:
    """Every time step of a ``data.Dataset`` as a policy would see and be trained on it.

    Returns ``histories (N, n_obs, 5)`` (states, oldest first), ``chunks (N, horizon, 2)``
    (the demonstrated actions from that step on), ``episode (N,)`` and ``t (N,)``.
    """
    out = {"histories": [], "chunks": [], "episode": [], "t": []}
    for e, (states, actions) in enumerate(ds.episodes(labels)):
        past, future = chunk_indices(len(actions), n_obs, horizon)
        out["histories"].append(states[past])
        out["chunks"].append(actions[future])
        out["episode"].append(np.full(len(actions), e))
        out["t"].append(np.arange(len(actions)))
    return {k: np.concatenate(v) for k, v in out.items()}


def make_samples(episodes, cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """(obs (N, n_obs, D) raw features, act (N, horizon, 2) raw actions) from demonstrations.

    ``episodes`` yields (states (T, 5), actions (T, 2)) pairs (``Dataset.episodes()``).
    """
    obs, act = [], []
    for states, actions in episodes:
        feats = features(states, cfg.obs)
        hist, future = chunk_indices(len(actions), cfg.n_obs, cfg.horizon)
        obs.append(feats[hist])
        chunk = actions[future]
        if cfg.action_frame == "relative":
            chunk = chunk - states[:, None, :2]
        elif cfg.action_frame == "block":
            chunk = to_block_frame(states, chunk)
        act.append(chunk)
    return np.concatenate(obs), np.concatenate(act)


class ChunkPolicy:
    """A trained network plus its normalisers; ``predict`` maps state histories to chunks.

    Args:
        config: the training config (objective, network shape, ...).
        net: a ``ConditionalMLP`` with ``obs_dim = n_obs * D`` and ``act_shape = (horizon, 2)``.
        obs_norm, act_norm: the ``Normaliser`` of the features and of the actions.
    """

    def __init__(self, config: TrainConfig, net, obs_norm: Normaliser, act_norm: Normaliser):
        self.config = config
        self.net = net.eval()
        self.obs_norm = obs_norm
        self.act_norm = act_norm
        self.objective = objectives.get(config.objective)

    # The ``policies.Policy`` protocol: what evaluation needs beyond ``predict``.
    @property
    def n_obs(self) -> int:
        return self.config.n_obs

    @property
    def horizon(self) -> int:
        return self.config.horizon

    @property
    def name(self) -> str:
        return self.config.objective

    @staticmethod
    def build_net(config: TrainConfig) -> ConditionalMLP | TemporalUNet:
        """The network of ``config``, with the observation columns its objective adds (the
        shortcut objectives pack a second time into the observation, ``OBS_EXTRA``)."""
        obs_dim = config.n_obs * FEATURE_DIMS[config.obs]
        obs_dim += objectives.declared(objectives.get(config.objective), "OBS_EXTRA")
        act_shape = (config.horizon, 2)
        if config.arch == "unet":
            if config.expansion != 1 or config.dropout:
                raise ValueError("expansion and dropout are MLP options (arch mlp)")
            return TemporalUNet(obs_dim, act_shape, hidden=config.hidden, depth=config.depth)
        if config.arch != "mlp":
            raise ValueError(f"unknown arch {config.arch!r}; valid: {', '.join(ARCHS)}")
        return ConditionalMLP(
            obs_dim, act_shape, hidden=config.hidden, depth=config.depth, cond=config.cond,
            expansion=config.expansion, dropout=config.dropout,
        )  # fmt: skip

    def encode_obs(self, obs_features: np.ndarray) -> torch.Tensor:
        """(B, n_obs, D) raw features -> (B, n_obs * D) normalised float32 tensor."""
        x = self.obs_norm.encode(obs_features).reshape(len(obs_features), -1)
        return torch.as_tensor(x, dtype=torch.float32)

    @torch.no_grad()
    def predict(
        self,
        state_history: np.ndarray,
        *,
        nfe: int | None = None,
        noise: str | None = None,
        generator: torch.Generator | None = None,
    ) -> np.ndarray:
        """(B, n_obs, 5) env states (oldest first) -> (B, horizon, 2) actions in pixels.

        ``nfe`` and ``noise`` are the objective's sampling options (its defaults when None).
        """
        sample = self.objective.sample(
            self.net,
            self.encode_history(state_history),
            (self.config.horizon, 2),
            nfe=nfe,
            noise=noise,
            generator=generator,
            **self.config.objective_kwargs(),
        )
        return self.decode_chunks(sample, state_history)

    def encode_history(self, state_history: np.ndarray) -> torch.Tensor:
        """(B, n_obs, 5) env states -> (B, n_obs * D) the network's normalised observation."""
        return self.encode_obs(features(state_history, self.config.obs))

    def decode_chunks(self, sample: torch.Tensor, state_history: np.ndarray) -> np.ndarray:
        """The network's (B, horizon, 2) output -> actions in pixels (world frame)."""
        chunk = self.act_norm.decode(sample.double().numpy())
        latest = np.asarray(state_history)[:, -1]
        if self.config.action_frame == "relative":
            chunk = chunk + latest[:, None, :2]
        elif self.config.action_frame == "block":
            chunk = from_block_frame(latest, chunk)
        return chunk

    # ------------------------------------------------------------------------ checkpoints
    def state(self, **extra) -> dict:
        """A ``torch.save``-able dict; weights are stored as float16 to keep files small."""
        return {
            "config": asdict(self.config),
            "weights": {k: v.half() for k, v in self.net.state_dict().items()},
            "obs_norm": [self.obs_norm.low.tolist(), self.obs_norm.high.tolist()],
            "act_norm": [self.act_norm.low.tolist(), self.act_norm.high.tolist()],
            **extra,
        }

    @classmethod
    def from_state(cls, state: dict) -> ChunkPolicy:
        config = TrainConfig.from_dict(state["config"])
        net = cls.build_net(config)
        net.load_state_dict({k: v.float() for k, v in state["weights"].items()})
        obs_norm = Normaliser(*(np.array(a) for a in state["obs_norm"]))
        act_norm = Normaliser(*(np.array(a) for a in state["act_norm"]))
        return cls(config, net, obs_norm, act_norm)

    def n_parameters(self) -> int:
        return sum(math.prod(p.shape) for p in self.net.parameters())
