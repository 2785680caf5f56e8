"""The loss conventions of ``toyexp.gcp.train.fit``: ours (summed over the chunk) and the authors'
(averaged over the horizon, times a loss scale, before clipping), and ``--preset paper``."""

import copy

import pytest
import torch

from minipusht.policies.chunk import PRESETS, TrainConfig
from minipusht.policies.training import cache_key
from toyexp.gcp import batched, nets, train

H, A = 4, 2


def _data(dtype=torch.float64):
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(32, 3, generator=gen, dtype=dtype)
    act = torch.randn(32, H, A, generator=gen, dtype=dtype)
    return obs, act


def _net(dtype=torch.float64):
    torch.manual_seed(0)
    return nets.ConditionalMLP(3, (H, A), hidden=8, depth=1).to(dtype)


def _config(steps=5, **kwargs) -> train.OptimConfig:
    return train.OptimConfig(steps=steps, batch_size=8, lr=1e-2, **kwargs)


def _fit(net, obs, act, objective="mip", steps=5, **kwargs):
    return train.fit(objective, net, (obs, act), _config(steps, **kwargs), seed=1,
                     progress=False)  # fmt: skip


@pytest.mark.parametrize("objective", ["regression", "flow", "mip"])
def test_horizon_mean_is_the_summed_loss_over_the_chunk_length(objective):
    obs, act = _data()
    summed = _fit(_net(), obs, act, objective, steps=1)
    averaged = _fit(_net(), obs, act, objective, steps=1, loss_reduction="horizon_mean")
    # the same network, batch and noise: one division by H apart (float64 rounding)
    assert averaged[0] == pytest.approx(summed[0] / H, rel=1e-12)
    config = _config(1, loss_reduction="horizon_mean")
    (seeds,) = train.fit_seeds(objective, [_net()], [(obs, act)], config, seeds=[1], progress=False)
    assert seeds == averaged  # fit trains this network through the same batched path
    flat = act[:, 0]
    net = nets.ConditionalMLP(3, A, hidden=8, depth=1).double()
    twin = copy.deepcopy(net)
    assert _fit(net, obs, flat, objective, steps=3) == _fit(
        twin, obs, flat, objective, steps=3, loss_reduction="horizon_mean"
    )  # flat actions have no horizon: nothing changes


def test_loss_scale_acts_before_the_clipping(monkeypatch):
    """The clip sees the scaled gradient (the authors' order: scale inside the loss, then clip):
    at the first step, same network, batch and noise, its norm is ``loss_scale`` times the
    unscaled one. Scaling after the clip, or not at all, gives a ratio of 1."""
    seen = []
    clip = torch.nn.utils.clip_grad_norm_

    def recording_clip(parameters, max_norm, *args, **kwargs):
        norm = clip(parameters, max_norm, *args, **kwargs)
        seen.append(norm.item())
        return norm

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", recording_clip)
    monkeypatch.setattr(batched, "can_stack", lambda net: False)  # the plain path's clip
    obs, act = _data()
    _fit(_net(), obs, act, steps=1, grad_clip=1e9)
    _fit(_net(), obs, act, steps=1, grad_clip=1e9, loss_scale=10.0)
    assert seen[1] == pytest.approx(10.0 * seen[0], rel=1e-12)  # float64 rounding


def test_bad_loss_options_name_the_valid_ones():
    obs, act = _data()
    with pytest.raises(ValueError, match="valid: sum, horizon_mean"):
        _fit(_net(), obs, act, steps=1, loss_reduction="mean")
    with pytest.raises(ValueError, match="positive"):
        _fit(_net(), obs, act, steps=1, loss_scale=0.0)


def test_the_paper_preset_takes_the_authors_loss_convention_and_defaults_keep_keys():
    paper = TrainConfig(**PRESETS["paper"])
    assert (paper.loss_reduction, paper.loss_scale, paper.grad_clip) == ("horizon_mean", 0.1, 10.0)
    assert paper.optim().loss_reduction == "horizon_mean"
    # the fields at their defaults leave every existing checkpoint's cache key as it was
    fields = TrainConfig.__dataclass_fields__
    assert TrainConfig.unkeyed(fields["loss_reduction"]) == TrainConfig.loss_reduction
    assert TrainConfig.unkeyed(fields["loss_scale"]) == TrainConfig.loss_scale
    base = TrainConfig(steps=10)
    assert cache_key(base, "d" * 64, 0) != cache_key(
        TrainConfig(steps=10, loss_reduction="horizon_mean"), "d" * 64, 0
    )
