"""Record the authors' losses and samplers on fixed inputs, for ``tests/test_authors_reference.py``.

Run by hand, never in CI, with the authors' code (MIT, ``shared/reference/authors-mip``; its
``COMMIT`` goes into the file) on the path; it needs torch only, with stub modules standing in
for ``loguru`` and ``torchvision`` (imported by ``mip`` but unused by the losses and samplers):

    python tests/data/make_authors_reference.py --authors ../shared/reference/authors-mip

It writes ``tests/data/authors_reference.npz``: the header (``commit``, ``torch``, their
``loss_scale``, ``t_star`` = t_two_step and ``discrete_dt`` at their config defaults), the
observations and the flat and chunked actions, the weights of the test's ``TinyNet`` (drawn
here from a seeded generator, stored so the test needs no random stream), and for every case
listed in the test (``LOSSES``, ``SAMPLERS``) every random number their code drew, in their
order, and their result: loss and flattened parameter gradient, or sampler output. In the CTM
cases one time pair is set 0.4 dt apart so that their clamp t >= s + dt acts. Their
network protocol is ``net(x, s, t, obs)``; the thin ``Theirs`` wrapper below calls the test's
network the way our objectives do (``_flowmap`` for the two-time flow maps).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import types
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
OUT = HERE / "authors_reference.npz"


def load_test():
    spec = importlib.util.spec_from_file_location(
        "test_authors_reference", HERE.parent / "test_authors_reference.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def import_authors(root: Path):
    for name in ("loguru", "torchvision", "torchvision.transforms"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["loguru"].logger = None
    sys.modules["torchvision"].transforms = sys.modules["torchvision.transforms"]
    sys.modules["torchvision.transforms.functional"] = types.ModuleType("functional")
    sys.path.insert(0, str(root))
    from mip import config, flow_map, interpolant, losses, samplers

    return config, flow_map, interpolant, losses, samplers


class Draws:
    """Stands in for ``torch`` inside their modules: every random draw comes from ``gen`` and is
    logged as ("normal" | "uniform", tensor); everything else is torch's."""

    def __init__(self, gen: torch.Generator, close_pair: float | None = None):
        self.gen, self.log, self.close_pair = gen, [], close_pair

    def __getattr__(self, name):
        return getattr(torch, name)

    def draw(self, kind: str, like: torch.Tensor) -> torch.Tensor:
        fn = torch.randn if kind == "normal" else torch.rand
        value = fn(like.shape, generator=self.gen, dtype=torch.float64)
        if self.close_pair is not None and [k for k, _ in self.log] == ["uniform"]:
            value[0] = self.log[0][1][0] + self.close_pair  # a pair closer than discrete_dt
        self.log.append((kind, value))
        return value.clone()

    def empty_like(self, like):
        draws = self

        class Pending:
            def normal_(self, mean, std):
                assert (mean, std) == (0, 1)
                return draws.draw("normal", like)

            def uniform_(self, low, high):
                assert (low, high) == (0, 1)
                return draws.draw("uniform", like)

        return Pending()

    def randn_like(self, like, device=None):
        return self.draw("normal", like)


class Theirs(torch.nn.Module):
    """Their ``net(x, s, t, obs) -> (output, extra)`` on our network: ``slot=None`` is a
    single-time network (their get_velocity passes t twice), "s"/"t" are ``_flowmap``'s maps."""

    def __init__(self, net, slot):
        super().__init__()
        self.inner, self.slot = net, slot

    def forward(self, xs, s, t, obs):
        if self.slot is None:
            return self.inner(obs, xs, t), None
        gap = torch.cat([obs, (t - s)[:, None]], dim=1)
        return self.inner(gap, xs, s if self.slot == "s" else t), None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--authors", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    torch.set_default_dtype(torch.float64)  # their torch.full / torch.zeros use the default
    test = load_test()
    config, flow_map, interpolant, losses, samplers = import_authors(args.authors.resolve())
    defaults = config.OptimizationConfig()
    gen = torch.Generator().manual_seed(20240601)
    out = {
        "commit": np.str_((args.authors / "COMMIT").read_text().strip()),
        "torch": np.str_(torch.__version__),
        "loss_scale": np.float64(defaults.loss_scale),
        "t_star": np.float64(defaults.t_two_step),
        "discrete_dt": np.float64(defaults.discrete_dt),
        "obs": torch.randn(test.BATCH, test.OBS_DIM, generator=gen).numpy(),
    }
    for shape, act_shape in test.SHAPES.items():
        out[f"act/{shape}"] = torch.randn(test.BATCH, *act_shape, generator=gen).numpy()
        for kind, obs_dim in (("net", test.OBS_DIM), ("map", test.OBS_DIM + 1)):
            size = sum(p.numel() for p in test.TinyNet(obs_dim, act_shape).parameters())
            out[f"weights/{shape}/{kind}"] = (0.7 * torch.randn(size, generator=gen)).numpy()

    def record(key: str, draws: Draws, result: dict) -> None:
        out[f"{key}/draw_kinds"] = np.array([k for k, _ in draws.log])
        for i, (_, value) in enumerate(draws.log):
            out[f"{key}/draw{i}"] = value.numpy()
        for name, value in result.items():
            out[f"{key}/{name}"] = value.detach().numpy()

    def flow_maps(shape, network):
        nets = test.networks(shape, out)
        if network == "net":
            return nets["net"], flow_map.FlowMap(Theirs(nets["net"], None))
        teacher = Theirs(nets["net"].requires_grad_(False), None)
        slot = "s" if network == "map" else "t"
        return nets["map"], flow_map.FlowMap(Theirs(nets["map"], slot), reference_net=teacher)

    def encoder(obs, _):
        return obs

    interp = interpolant.Interpolant("linear")
    for key in test.loss_keys():
        case, shape, norm = key.split("/")
        fn, network, _, delta_t = test.LOSSES[case]
        student, fm = flow_maps(shape, network)
        cfg = config.OptimizationConfig(norm_type=norm)
        # CTM's first pair of uniforms holds one (s, t) closer than discrete_dt: their t clamp bites
        draws = Draws(gen, 0.4 * cfg.discrete_dt if case.startswith("ctm") else None)
        losses.torch = draws
        obs, act = torch.as_tensor(out["obs"]), torch.as_tensor(out[f"act/{shape}"])
        loss, _ = getattr(losses, fn)(
            cfg, fm, encoder, interp, act, obs, torch.full((test.BATCH,), delta_t)
        )
        grad = torch.autograd.grad(loss, list(student.parameters()))
        record(f"loss/{key}", draws, {"loss": loss, "grad": torch.cat([g.flatten() for g in grad])})
    for key in test.sampler_keys():
        name, shape, mode, steps = key.split("/")
        network = test.SAMPLERS[name][0]
        _, fm = flow_maps(shape, network)
        draws = Draws(gen)
        samplers.torch = draws
        cfg = config.OptimizationConfig(num_steps=int(steps), sample_mode=mode)
        act_0 = torch.zeros(test.BATCH, *test.SHAPES[shape])  # their samplers use its shape only
        with torch.no_grad():
            sample = getattr(samplers, name.removesuffix("_t"))(
                cfg, fm, encoder, act_0, torch.as_tensor(out["obs"])
            )
        record(f"sample/{key}", draws, {"sample": sample})
    np.savez_compressed(args.out, **out)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} KB, {len(out)} arrays)")


if __name__ == "__main__":
    main()
