"""Our objectives against the authors' own code on identical recorded inputs.

``tests/data/make_authors_reference.py`` (run by hand, never in CI) ran the authors' losses and
samplers (``shared/reference/authors-mip``, commit in the file's ``commit``) on the network below
with stored float64 weights, a fixed batch, flat ``(B, 4)`` and chunked ``(B, 4, 2)`` actions,
and wrote to ``tests/data/authors_reference.npz`` every random number their code drew, their
loss, its gradient with respect to every parameter, and their sampler outputs. Here the same
inputs and the same draws go through our objectives (``replay``; a conversion may rearrange the
draws, e.g. their two uniforms into our (2, B) time pair). Our ``loss`` returns per-sample
losses, theirs the batch mean: the mean of ours (the one ``toyexp.gcp.train.fit`` minimises) is
compared. Each result must equal theirs to a relative 1e-6, directly or after the one
conversion in ``CONVERSIONS`` (samplers: ``SAMPLERS``), and every conversion's wording must
appear in that objective's own docstring, so the docstring and this test cannot drift apart.
"""

import re
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import torch

from toyexp.gcp.objectives import (
    _common,
    ctm,
    flow,
    lmd,
    meanflow,
    mip,
    mip_obs,
    regression,
    straight_flow,
    tsd,
)

PATH = Path(__file__).parent / "data" / "authors_reference.npz"
BATCH, OBS_DIM, HIDDEN = 5, 3, 16
SHAPES = {"flat": (4,), "chunk": (4, 2)}
STEPS = (1, 2, 3, 9)
MODES = {"stochastic": "gaussian", "zero": "zero"}  # their sample_mode -> our noise
# Float64 on both sides; the two codes only sum in different orders (per step then over the
# horizon, vmap against a batched JVP), which moves results by ~1e-15 relative. 1e-6 is the
# issue's threshold: far above rounding, far below what any one-line change to an objective does.
TOL = 1e-6
# For CTM and MeanFlow, whose gradients differ by design (a stop-gradient placed otherwise):
# their gradient must differ from ours by more than rounding could explain.
DIFFERENT = 1e-3


class TinyNet(torch.nn.Module):
    """net(obs, x, t) = W2 tanh(W1 [obs, x flattened, t] + b1) + b2, reshaped like x.

    Smooth (the flow maps take Jacobian-vector products of it), float64, and small; its weights
    come from the reference file so the test does not depend on torch's random streams.
    """

    def __init__(self, obs_dim: int, act_shape: tuple[int, ...]):
        super().__init__()
        n = int(np.prod(act_shape))
        self.l1 = torch.nn.Linear(obs_dim + n + 1, HIDDEN, dtype=torch.float64)
        self.l2 = torch.nn.Linear(HIDDEN, n, dtype=torch.float64)

    def forward(self, obs, x, t):
        h = torch.tanh(self.l1(torch.cat([obs, x.flatten(1), t[:, None]], dim=1)))
        return self.l2(h).view(x.shape)

    def load_flat(self, flat) -> "TinyNet":
        torch.nn.utils.vector_to_parameters(
            torch.as_tensor(flat, dtype=torch.float64), self.parameters()
        )
        return self


def networks(shape: str, weights) -> dict[str, TinyNet]:
    """The stored networks: "net" has obs_dim inputs (every single-time objective, and the flow
    maps' teacher); "map" has obs_dim + 1 (the flow maps' student, ``_flowmap``)."""
    act_shape = SHAPES[shape]
    return {
        "net": TinyNet(OBS_DIM, act_shape).load_flat(weights[f"weights/{shape}/net"]),
        "map": TinyNet(OBS_DIM + 1, act_shape).load_flat(weights[f"weights/{shape}/map"]),
    }


@contextmanager
def replay(draws):
    """Our ``torch.randn`` / ``torch.rand`` calls return ``draws`` [(kind, tensor)] in order,
    each checked for its kind and shape; afterwards every draw must have been used."""
    queue = list(draws)

    def drawer(kind):
        def draw(*size, generator=None, dtype=None, device=None):
            shape = tuple(size[0]) if len(size) == 1 and not isinstance(size[0], int) else size
            assert queue, f"our objective drew one more {kind} {shape} than the replay holds"
            want, value = queue.pop(0)
            assert (want, tuple(value.shape)) == (kind, tuple(shape)), (want, value.shape, shape)
            return value.to(dtype or value.dtype)

        return draw

    with (
        mock.patch.object(torch, "randn", drawer("randn")),
        mock.patch.object(torch, "rand", drawer("rand")),
    ):
        yield
    assert not queue, f"our objective left {len(queue)} recorded draws unused"


@dataclass
class Case:
    """One recorded loss: what our side gets (``net``/``teacher``, inputs, their draws)."""

    net: TinyNet
    teacher: TinyNet
    obs: torch.Tensor
    act: torch.Tensor
    norm: str
    draws: list  # their draws in their order: [("normal" | "uniform", tensor)]
    delta_t: float
    scale: float  # their loss_scale
    t_star: float  # their t_two_step
    dt: float  # their discrete_dt

    def their(self, kind: str) -> list[torch.Tensor]:
        return [value for k, value in self.draws if k == kind]

    def horizon(self) -> int:
        return self.act.shape[1] if self.act.dim() == 3 else 1

    def dims(self) -> int:
        return self.act[0].numel()

    def weights(self) -> tuple[float, float]:
        """Their two-pass terms: errors divided by t* and 1 - t* before the norm."""
        p = 2 if self.norm == "l2" else 1
        return 1 / self.t_star**p, 1 / (1 - self.t_star) ** p

    def capped_pair(self, clamp_dt: float = 0.0):
        """Their (s, t) from two uniforms, s >= t - delta_t, then t >= s + clamp_dt."""
        u1, u2 = self.their("uniform")[:2]
        s, t = torch.minimum(u1, u2), torch.maximum(u1, u2)
        s = torch.maximum(s, t - self.delta_t)
        return s, torch.maximum(t, s + clamp_dt)


def terms(module, call):
    """``call()`` with ``module.error`` logged: the list of per-term errors (their sum checked)."""
    logged = []

    def logging_error(pred, target, norm):
        logged.append(_common.error(pred, target, norm))
        return logged[-1]

    with mock.patch.object(module, "error", logging_error):
        total = call()
    assert torch.allclose(total, sum(logged), rtol=1e-12, atol=0)
    return logged


# ---- The conversions: each is (our module, the words its docstring must hold, theirs from ours) --


def plain(module):
    """Ours times loss_scale, over H (their get_norm sums the last axis; torch.mean averages the
    batch and the horizon)."""

    def convert(c: Case):
        normal, uniform = [("randn", z) for z in c.their("normal")], c.their("uniform")
        draws = normal + [("rand", t) for t in uniform]  # ours: z first, then t (flow)
        with replay(draws):
            ours = module.loss(c.net, c.obs, c.act, norm=c.norm)
        return c.scale * ours / c.horizon()

    return convert


def mip_convert(c: Case):
    (z,) = c.their("normal")
    with replay([("randn", z + c.act)]):  # ours t* a + (1 - t*)(z + a) = their a + (1 - t*) z
        e0, e1 = terms(mip, lambda: mip.loss(c.net, c.obs, c.act, norm=c.norm))
    w0, w1 = c.weights()
    return c.scale * (w0 * e0 + w1 * e1) / c.horizon()


def mip_origin_convert(c: Case):
    (z,) = c.their("normal")
    z_obs = torch.zeros_like(c.obs)  # multiplied by obs_noise = 0

    def call():
        return mip_obs.loss(c.net, c.obs, c.act, norm=c.norm, obs_noise=0.0)

    with replay([("randn", z_obs), ("randn", z)]):
        e0, e1 = terms(mip_obs, call)
    w0, w1 = c.weights()
    return c.scale * (w0 * e0 + w1 * e1) / c.horizon()


def tsd_convert(c: Case):
    """Their TSD is documented in ``tsd.py`` but not implemented: built from that description
    with our shared pieces (first pass from z, target and second input a + (1 - t*) z')."""
    z, z2 = c.their("normal")
    target = c.act + (1 - c.t_star) * z2
    first = _common.at_time(c.net, c.obs, z, 0.0)
    second = _common.at_time(c.net, c.obs, target, c.t_star)
    w0, w1 = c.weights()
    e = w0 * _common.error(first, target, c.norm) + w1 * _common.error(second, c.act, c.norm)
    return c.scale * e / c.horizon()


def lmd_convert(c: Case):
    (z,) = c.their("normal")
    with replay([("randn", z), ("rand", torch.stack(c.capped_pair()))]):
        ours = lmd.loss(c.net, c.obs, c.act, teacher=c.teacher, norm=c.norm)
    return c.scale * ours / c.dims()


def ctm_convert(c: Case):
    (z,) = c.their("normal")
    s, t = c.capped_pair(clamp_dt=c.dt)
    h = c.dt / (t - s)  # r = s + h (t - s) = s + dt
    with replay([("randn", z), ("rand", torch.stack([s, t])), ("rand", h)]):
        ours = ctm.loss(
            c.net, c.obs, c.act, teacher=c.teacher, norm=c.norm, solver_steps=1, dsm_weight=0.0
        )
    return c.scale * ours / (c.dt**2 * c.dims())


def ctm_gradient(c: Case):
    """Their gradient also flows through the target: ours with the target's no_grad lifted."""
    with mock.patch.object(torch, "no_grad", nullcontext):
        return ctm_convert(c)


def meanflow_convert(c: Case):
    (z,) = c.their("normal")
    t_flow, u1, u2 = c.their("uniform")  # their order: the flow term's t, then the mf pair
    pair = replace(c, draws=[("uniform", u1), ("uniform", u2)]).capped_pair()

    def flow_net(obs, x, t):  # their get_velocity on the map network: gap column 0
        return c.net(torch.cat([obs, torch.zeros_like(t)[:, None]], dim=1), x, t)

    with replay([("randn", z), ("rand", t_flow)]):
        ours_flow = flow.loss(flow_net, c.obs, c.act, norm=c.norm)
    never = torch.ones_like(t_flow)  # with equal_fraction = 0 no t is set to s
    with replay([("randn", z), ("rand", torch.stack(pair)), ("rand", never)]):
        ours_mf = meanflow.loss(c.net, c.obs, c.act, norm=c.norm, equal_fraction=0.0)
    return c.scale * (ours_flow + ours_mf) / c.horizon()


HORIZON = "times ``loss_scale``, divided by H on a chunk"
WEIGHTS = "weighted 1/t*^2 and 1/(1 - t*)^2 (L2) or 1/t* and 1/(1 - t*) (L1)"
CAP = "fed s = max(s, t - delta_t)"
PER_DIM = "times ``loss_scale``, divided by the number of action dimensions (H A on a chunk)"


@dataclass
class Conversion:
    """``convert(case)`` is their loss from ours. ``gradient``: "same" if its gradient is theirs
    too; otherwise theirs differs from ours by design, and ``gradient(case)``, if given, is a
    loss whose gradient is theirs."""

    module: object
    words: tuple[str, ...]
    convert: object
    gradient: object = "same"


# case -> (their loss function, our network, norms, their delta_t)
LOSSES = {
    "regression": ("regression_loss", "net", ("l2", "l1"), 1.0),
    "straight_flow": ("straight_flow_loss", "net", ("l2", "l1"), 1.0),
    "flow": ("flow_loss", "net", ("l2", "l1"), 1.0),
    "tsd": ("tsd_loss", "net", ("l2", "l1"), 1.0),
    "mip": ("mip_loss", "net", ("l2", "l1"), 1.0),
    "mip_origin": ("mip_origin_loss", "net", ("l2", "l1"), 1.0),
    "lmd": ("lmd_loss", "map", ("l2",), 1.0),  # theirs has no norm option: squared error
    "lmd_capped": ("lmd_loss", "map", ("l2",), 0.3),
    "ctm": ("ctm_loss", "map", ("l2",), 1.0),
    "ctm_capped": ("ctm_loss", "map", ("l2",), 0.3),
    "meanflow": ("mf_loss", "map_t", ("l2", "l1"), 1.0),
    "meanflow_capped": ("mf_loss", "map_t", ("l2",), 0.3),
}
CONVERSIONS = {
    "regression": Conversion(
        regression, (f"``regression_loss`` is ours {HORIZON}",), plain(regression)
    ),
    "straight_flow": Conversion(
        straight_flow, (f"``straight_flow_loss`` is ours {HORIZON}",), plain(straight_flow)
    ),
    "flow": Conversion(flow, (f"``flow_loss`` is ours {HORIZON}",), plain(flow)),
    "tsd": Conversion(
        tsd,
        (
            "``tsd_loss`` trains the first pass from z to a + (1 - t*) z' with an independent z', "
            "the second on a + (1 - t*) z'",
            f"its terms {WEIGHTS}, {HORIZON}",
        ),
        tsd_convert,
    ),
    "mip": Conversion(
        mip,
        (f"``mip_loss`` is ours fed z + a in place of z, with the terms {WEIGHTS}, {HORIZON}",),
        mip_convert,
    ),
    "mip_origin": Conversion(
        mip_obs,
        (f"``mip_origin_loss`` is ours at ``obs_noise=0`` with the terms {WEIGHTS}, {HORIZON}",),
        mip_origin_convert,
    ),
    "lmd": Conversion(lmd, (f"``lmd_loss`` is ours {PER_DIM}",), lmd_convert),
    "lmd_capped": Conversion(lmd, (f"``lmd_loss`` is ours {PER_DIM}", CAP), lmd_convert),
    "ctm": Conversion(
        ctm,
        (
            "``ctm_loss`` is ours at ``solver_steps=1``, ``dsm_weight=0`` and h = dt / (t - s) "
            "(so r = s + dt), fed s = max(s, t - delta_t) and then t = max(t, s + dt)",
            "divided by dt^2 and by the number of action dimensions (H A on a chunk)",
            "their gradient also flows through the target",
        ),
        ctm_convert,
        ctm_gradient,
    ),
    "meanflow": Conversion(
        meanflow,
        (
            "``mf_loss`` is ``flow``'s loss at its own t plus ours at ``equal_fraction=0``, "
            f"one z for both, {HORIZON}",
            "their gradient flows through the u and d/ds u of the target",
        ),
        meanflow_convert,
        None,
    ),
}
CONVERSIONS["ctm_capped"] = CONVERSIONS["ctm"]  # its words hold the cap
CONVERSIONS["meanflow_capped"] = Conversion(
    meanflow, (*CONVERSIONS["meanflow"].words, CAP), meanflow_convert, None
)

# their sampler -> (our network, their num_steps, their sample_modes, [(our module, our kwargs,
# the words its docstring must hold)]); nfe and noise come from num_steps and sample_mode.
SAMPLERS = {
    "ode_sampler": ("net", STEPS, tuple(MODES), [(flow, {}, "``ode_sampler`` is ours")]),
    "regression_sampler": (
        "net",
        (1,),
        ("zero",),
        [
            (regression, {}, "``regression_sampler`` is ours"),
            (straight_flow, {}, "``regression_sampler`` is ours at ``nfe = 1`` with z = 0"),
        ],
    ),
    "mip_sampler": (
        "net",
        (2,),
        ("zero",),
        [
            (tsd, {"variant": "appendix"}, '``mip_sampler``, is ours at ``variant="appendix"``'),
            (mip_obs, {}, "``mip_sampler`` is ours"),
        ],
    ),
    "mip_origin_sampler": ("net", (2,), ("zero",), [(mip, {}, "``mip_origin_sampler`` is ours")]),
    "flow_map_sampler": (
        "map",
        STEPS,
        tuple(MODES),
        [(ctm, {}, "``flow_map_sampler`` is ours"), (lmd, {}, "``flow_map_sampler`` is ours")],
    ),
    "flow_map_sampler_t": (
        "map_t",
        STEPS,
        tuple(MODES),
        [(meanflow, {}, "``flow_map_sampler`` is ours")],
    ),
}


def loss_keys():
    return [
        f"{case}/{shape}/{norm}" for case, (_, _, norms, _) in LOSSES.items()
        for shape in SHAPES for norm in norms
    ]  # fmt: skip


def sampler_keys():
    return [
        f"{name}/{shape}/{mode}/{steps}"
        for name, (_, all_steps, modes, _) in SAMPLERS.items()
        for shape in SHAPES
        for mode in modes
        for steps in all_steps
    ]


# ---- The test ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ref():
    return np.load(PATH)


def rel(ours: torch.Tensor, theirs) -> float:
    theirs = torch.as_tensor(theirs, dtype=torch.float64)
    return float((ours.detach() - theirs).abs().max() / theirs.abs().max())


def draws_of(ref, key: str) -> list:
    kinds = [str(k) for k in ref[f"{key}/draw_kinds"]]
    return [(k, torch.as_tensor(ref[f"{key}/draw{i}"])) for i, k in enumerate(kinds)]


def flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_header_names_commit(ref):
    assert re.fullmatch(r"[0-9a-f]{40}", str(ref["commit"]))
    assert float(ref["loss_scale"]) != 1.0  # recorded at their default, so the factor is tested


@pytest.mark.parametrize("key", loss_keys())
def test_loss_and_gradient(ref, key):
    case, shape, norm = key.split("/")
    _, network, _, delta_t = LOSSES[case]
    nets = networks(shape, ref)
    flow_map = network.startswith("map")
    student = nets["map" if flow_map else "net"]
    conversion = CONVERSIONS[case]
    c = Case(
        student,
        nets["net"].requires_grad_(False) if flow_map else None,
        torch.as_tensor(ref["obs"]),
        torch.as_tensor(ref[f"act/{shape}"]),
        norm,
        draws_of(ref, f"loss/{key}"),
        delta_t,
        float(ref["loss_scale"]),
        float(ref["t_star"]),
        float(ref["discrete_dt"]),
    )
    ours = conversion.convert(c).mean()  # per-sample losses -> the batch mean fit minimises
    assert rel(ours, ref[f"loss/{key}/loss"]) <= TOL
    theirs = ref[f"loss/{key}/grad"]
    if conversion.gradient == "same":
        assert rel(gradient(ours, student), theirs) <= TOL
        return
    # The docstring says their gradient differs from ours (a stop-gradient placed otherwise) ...
    assert rel(gradient(ours, student), theirs) > DIFFERENT
    if conversion.gradient is not None:  # ... and, for CTM, how: ours without it is theirs
        assert rel(gradient(conversion.gradient(c).mean(), student), theirs) <= TOL


def gradient(loss, net) -> torch.Tensor:
    return torch.cat([g.flatten() for g in torch.autograd.grad(loss, list(net.parameters()))])


@pytest.mark.parametrize("key", sampler_keys())
def test_sampler(ref, key):
    name, shape, mode, steps = key.split("/")
    network, _, _, ours_list = SAMPLERS[name]
    nets = networks(shape, ref)
    net = nets["map" if network.startswith("map") else "net"]
    obs = torch.as_tensor(ref["obs"])
    draws = [("randn", z) for _, z in draws_of(ref, f"sample/{key}")]
    for module, kwargs, _ in ours_list:
        with replay(draws):
            ours = module.sample(
                net, obs, SHAPES[shape], nfe=int(steps), noise=MODES[mode], **kwargs
            )
        assert rel(ours, ref[f"sample/{key}/sample"]) <= TOL, module.NAME


@pytest.mark.parametrize("case", list(CONVERSIONS))
def test_docstring_states_the_conversion(case):
    conversion = CONVERSIONS[case]
    for words in conversion.words:
        assert flat(words) in flat(conversion.module.__doc__), (conversion.module.NAME, words)


@pytest.mark.parametrize("name", list(SAMPLERS))
def test_docstring_states_the_sampler(name):
    for module, _, words in SAMPLERS[name][3]:
        assert flat(words) in flat(module.__doc__), (module.NAME, words)


def test_every_key_recorded(ref):
    """The file holds every case this test replays, and nothing it does not."""
    expected = {f"loss/{k}/loss" for k in loss_keys()} | {
        f"sample/{k}/sample" for k in sampler_keys()
    }
    recorded = {k for k in ref.files if k.endswith(("/loss", "/sample"))}
    assert recorded == expected
