"""Checks for the coursework of ``tutorial/00_taxonomy.ipynb``."""

import torch

from toyexp.gcp import nets, objectives

from .guard import Against, call_without, library_objectives

LIBRARY_NAMES = ("residual_regression", "mip_nosup")  # the exercise's two library objectives
#: check_components grades against the library's COMPONENTS of those two
COMPONENTS = Against(*(f"toyexp.gcp.objectives.{name}.COMPONENTS" for name in LIBRARY_NAMES))
#: check_regression_loss grades against the library's objectives (the loss is written from scratch)
REGRESSION = library_objectives(shared=False)
#: check_sf_l1_optimum: derived, not trained or sampled (the library's objectives, training loop
#: and toy data are refused)
L1_OPTIMUM = Against(
    *REGRESSION.functions,
    forbid=("toyexp.gcp.train.*", "toyexp.population.*"),
    label="training or sampling the toy "
    "(toyexp.gcp.objectives, toyexp.gcp.train, toyexp.population)",
)


def _batch(seed: int):
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    net = nets.ConditionalMLP(2, 3, hidden=16, depth=1)
    return net, torch.randn(8, 2, generator=gen), torch.randn(8, 3, generator=gen)


def check_regression_loss(student_loss) -> None:
    """``student_loss(net, obs, act)``: Eq. (regression), L2, summed over action dimensions and
    averaged over the batch, differentiable in the network's parameters, written without the
    library's objectives."""
    for seed in (0, 1):
        net, obs, act = _batch(seed)
        want = objectives.get("regression").loss(net, obs, act).mean()  # the batch mean
        got = call_without(student_loss, REGRESSION, net, obs, act, what="my_regression_loss")
        assert torch.is_tensor(got) and got.dim() == 0, "return a scalar tensor"
        if torch.allclose(got, want / act.shape[1], rtol=1e-4):
            raise AssertionError(
                "off by the action dimension: sum the squared error over action dimensions, "
                "then average over the batch"
            )
        assert torch.allclose(got, want, rtol=1e-4), f"loss {got.item():.5f} != {want.item():.5f}"
        assert got.requires_grad, "the loss must be differentiable (do not detach the output)"


def check_sf_l1_optimum(student_optimum) -> None:
    """``student_optimum(o)``: the population optimum of straight flow trained with the *L1*
    loss on the notebook's bimodal toy (a = +1 w.p. (1 + 0.7 o) / 2, else -1), for ``o`` of
    shape (N, 1) with o != 0 (at o = 0 every value in [-1, 1] is optimal)."""
    o = torch.tensor([-0.9, -0.5, -0.2, -0.05, 0.05, 0.2, 0.5, 0.9])[:, None]
    got = torch.as_tensor(call_without(student_optimum, L1_OPTIMUM, o, what="sf_l1_optimum"))
    got = got.float()
    assert got.shape == o.shape, f"return shape {tuple(o.shape)}, got {tuple(got.shape)}"
    if torch.allclose(got, 0.7 * o, atol=1e-3):
        raise AssertionError(
            "0.7 o = E[a | o] minimises the *squared* error; which statistic of a | o minimises "
            "the expected absolute error?"
        )
    if torch.allclose(got, -torch.sign(o), atol=1e-3):
        raise AssertionError("that is the minority mode at every o; check the sign")
    assert torch.allclose(got, torch.sign(o), atol=1e-3), (
        "not the L1 optimum: z is independent of a, so at every o the best constant is a "
        "minimiser of E|c - a| over the two-point distribution of a | o"
    )


#: The taxonomy of the two objectives that exist only in the notebook's Exercise 3.
NOTEBOOK_OBJECTIVES = {
    # ||pi(o + 0.1 xi, 0, 0) - a||^2: random inputs in training, one pass, a point target.
    "noisy_obs_regression": {
        "distributional": False,
        "stochasticity": True,
        "supervised_iteration": False,
    },
    # three chained passes at t = 0, 0.5, 0.9, each with target a, inputs t a (no noise).
    "three_pass_rr": {
        "distributional": False,
        "stochasticity": False,
        "supervised_iteration": True,
    },
}


def _truth(name: str) -> dict:
    if name in NOTEBOOK_OBJECTIVES:
        return NOTEBOOK_OBJECTIVES[name]
    return dict(objectives.get(name).COMPONENTS)


def check_components(student_components) -> None:
    """``student_components()`` returns the three components of ``residual_regression``,
    ``mip_nosup`` and the notebook's ``noisy_obs_regression`` and ``three_pass_rr``, keyed by
    objective name."""
    answer = call_without(student_components, COMPONENTS, what="components()")
    for name in ("residual_regression", "mip_nosup", "noisy_obs_regression", "three_pass_rr"):
        assert name in answer, f"missing {name!r}"
        truth = _truth(name)
        assert set(answer[name]) == set(truth), f"{name}: keys must be {sorted(truth)}"
        for key, value in truth.items():
            assert answer[name][key] == value, (
                f"{name}: {key!r} = {answer[name][key]} is wrong; re-read that component's "
                "definition in the notebook's first cell and apply it to the loss"
            )
