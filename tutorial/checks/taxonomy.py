"""Checks for the coursework of ``tutorial/00_taxonomy.ipynb``."""

import torch

from toyexp import nets, objectives


def _batch(seed: int):
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(2, 3, hidden=16, depth=1)
    return net, torch.randn(8, 2, generator=gen), torch.randn(8, 3, generator=gen)


def check_regression_loss(student_loss) -> None:
    """``student_loss(net, obs, act)``: Eq. (regression), L2, summed over action dimensions and
    averaged over the batch, differentiable in the network's parameters."""
    for seed in (0, 1):
        net, obs, act = _batch(seed)
        got = student_loss(net, obs, act)
        want = objectives.get("regression").loss(net, obs, act)
        assert torch.is_tensor(got) and got.dim() == 0, "return a scalar tensor"
        if torch.allclose(got, want / act.shape[1], rtol=1e-4):
            raise AssertionError(
                "off by the action dimension: sum the squared error over action dimensions, "
                "then average over the batch"
            )
        assert torch.allclose(got, want, rtol=1e-4), f"loss {got.item():.5f} != {want.item():.5f}"
        assert got.requires_grad, "the loss must be differentiable (do not detach the output)"


def check_sf_optimum(student_optimum) -> None:
    """``student_optimum(o)``: straight flow's population optimum on the bimodal toy of the
    notebook (a = +1 w.p. (1 + 0.7 o) / 2, else -1), for ``o`` of shape (N, 1)."""
    o = torch.linspace(-1, 1, 11)[:, None]
    got = student_optimum(o)
    assert got.shape == o.shape, f"return shape {tuple(o.shape)}, got {tuple(got.shape)}"
    if torch.allclose(got.abs(), torch.ones_like(got)):
        raise AssertionError(
            "that is a mode; SF's loss is a squared error and z is independent of a"
        )
    assert torch.allclose(got, 0.7 * o, atol=1e-4), "not E[a | o] for this toy"


def check_components(student_components) -> None:
    """``student_components()`` returns the COMPONENTS dicts of ``residual_regression`` and
    ``mip_nosup``, keyed by objective name."""
    answer = student_components()
    for name in ("residual_regression", "mip_nosup"):
        assert name in answer, f"missing {name!r}"
        truth = objectives.get(name).COMPONENTS
        assert set(answer[name]) == set(truth), f"{name}: keys must be {sorted(truth)}"
        for key, value in truth.items():
            assert answer[name][key] == value, f"{name}: {key!r} should be {value}"
