"""Training throughput against the machine's matmul peak (``python -m minipusht.bench``, and
``--roofline`` for this part alone), printed, never asserted.

In one run: the machine (CPU model and PyTorch's CPU capability, e.g. AVX2 or AVX512), the
single-thread float32 and bfloat16 matmul peaks, then for the default network before the recipe
search (MLP 128 x 3), the search's best MLP (256 x 4) and the recipe's temporal U-Net, trained
by ``toyexp.gcp.train.fit`` for regression and MIP: steps/s, counted FLOP per step, GFLOP/s, the
fraction of its precision's peak and the minutes per ``TrainConfig().steps`` steps.

Beside the U-Net's figures, a measured bound: its convolutions alone (every convolution call of
one training step, at the step's shapes and with the same kernels, forward and backward) timed
interleaved with whole training steps. Their GFLOP/s is what those kernels give on this
machine, and the step's FLOP over the convolutions' time alone is the fraction of the peak a
step would reach if all its other work (normalisation, activations, FiLM, the optimiser, the
data) cost nothing: an upper bound for any change that keeps these convolution kernels.
Then the two changes a speed-up would try first, each as a ratio measured in the same run:
the convolutions as unfold + matmul (``im2col_ratio``) and the network ``torch.compile``d
(``compiled_ratio``). Without native bfloat16 (its peak below float32's) its rows are skipped.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from minipusht.bench import _optim, _random_run, _timed

NETWORKS = (
    {"arch": "mlp", "hidden": 128, "depth": 3, "precision": "fp32"},  # before the search
    {"arch": "mlp", "hidden": 256, "depth": 4, "precision": "fp32"},
    {"arch": "mlp", "hidden": 256, "depth": 4, "precision": "bf16"},  # the MLP's best
    {"arch": "unet", "hidden": 16, "depth": 2, "precision": "fp32"},  # the recipe
    {"arch": "unet", "hidden": 16, "depth": 2, "precision": "bf16"},
)


def machine() -> str:
    """The CPU's model name and x86 family (the generation, which sets the speed), and PyTorch's
    CPU capability, the kernel family its operators dispatch to (``AVX2``, ``AVX512``, ...):
    fields of ``toyexp.plumbing.records.machine()``."""
    from toyexp.plumbing.records import machine as recorded

    made_on = recorded()
    return (
        f"{made_on['cpu']} ({made_on['cpu_id']}), "
        f"PyTorch CPU capability {made_on['cpu_capability']}"
    )


def _net_name(config) -> str:
    """``MLP 256x4`` (width x blocks) or ``U-Net 16x2`` (base channels x levels)."""
    return f"{'U-Net' if config.arch == 'unet' else 'MLP'} {config.hidden}x{config.depth}"


def training_roofline(
    steps: int = 200, precisions: tuple[str, ...] = ("fp32", "bf16")
) -> list[dict]:
    """Steps/s and GFLOP/s of ``toyexp.gcp.train.fit`` for regression and MIP and each of
    ``NETWORKS`` in ``precisions`` (random data of the Push-T shapes; one thread)."""
    from minipusht.policies.chunk import TrainConfig
    from minipusht.policies.training import flop_per_step
    from toyexp.gcp.train import fit

    out = []
    for objective in ("regression", "mip"):
        for changes in (n for n in NETWORKS if n["precision"] in precisions):
            config = replace(TrainConfig(objective=objective), **changes)
            data, net, kw = _random_run(config)
            fit(objective, net, data, _optim(config, 20), **kw)  # warm-up
            timed = _optim(config, steps)
            seconds = _timed(lambda: fit(objective, net, data, timed, **kw))  # noqa: B023
            flop = flop_per_step(config)
            out.append({
                "network": f"{objective} {_net_name(config)} {config.precision}",
                "precision": config.precision,
                "steps_per_s": steps / seconds,
                "gflop_per_step": flop / 1e9,
                "gflops": flop * steps / seconds / 1e9,
            })  # fmt: skip
    return out


def conv_replay(objective: str, net: nn.Module, obs: torch.Tensor, act: torch.Tensor):
    """A callable that replays every convolution call of one training step of ``objective``
    on the batch ``obs (B, obs_dim)``, ``act (B, H, A)``: each convolution module found by
    forward hooks during one loss evaluation (MIP calls the network twice), run forward on a
    random input of its recorded shape (requiring a gradient where the recorded input did) and
    backward from a random output gradient (inputs seeded; weight gradients accumulate in
    ``net``)."""
    from toyexp.gcp import objectives

    calls, hooks = [], []
    for module in net.modules():
        if isinstance(module, (nn.Conv1d, nn.ConvTranspose1d)):
            hook = module.register_forward_hook(
                lambda m, args, _: calls.append((m, args[0].shape, args[0].requires_grad))
            )
            hooks.append(hook)
    try:
        objectives.get(objective).loss(net, obs, act, generator=torch.Generator().manual_seed(0))
    finally:
        for hook in hooks:
            hook.remove()
    gen = torch.Generator().manual_seed(0)
    inputs = [torch.randn(shape, generator=gen).requires_grad_(grad) for _, shape, grad in calls]
    with torch.no_grad():
        grads = [
            torch.randn(m(x).shape, generator=gen)
            for (m, _, _), x in zip(calls, inputs, strict=True)
        ]

    def convolutions(conv1d=None) -> None:
        """One replay; ``conv1d(module, x)`` in place of each ``Conv1d`` module's own call."""
        for (module, _, _), x, grad in zip(calls, inputs, grads, strict=True):
            plain = conv1d is None or not isinstance(module, nn.Conv1d)
            (module(x) if plain else conv1d(module, x)).backward(grad)

    convolutions.calls = len(calls)
    return convolutions


def im2col_conv1d(module: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """``module(x)`` as one matmul, x (B, C, L) -> (B, O, L'): the input unfolded into its
    (B * L', C * K) windows times the (C * K, O) weights (zero padding, no dilation or groups).
    The alternative to oneDNN's direct convolution that a speed-up would reach for first."""
    (pad,), (stride,), (out, width, k) = module.padding, module.stride, module.weight.shape
    windows = F.pad(x, (pad, pad)).unfold(2, k, stride)  # (B, C, L', K)
    batch, length = x.shape[0], windows.shape[2]
    y = (
        windows.permute(0, 2, 1, 3).reshape(batch * length, width * k)
        @ module.weight.reshape(out, width * k).t()
    )
    if module.bias is not None:
        y = y + module.bias
    return y.reshape(batch, length, out).permute(0, 2, 1)


def im2col_ratio(objective: str, steps: int = 10, repeats: int = 5) -> float:
    """For the recipe's U-Net: the median seconds of ``conv_replay`` with every ``Conv1d`` as
    ``im2col_conv1d`` over the median with the modules' own kernels, timed in turn (one
    thread; a transposed convolution runs its own kernel in both)."""
    from minipusht.policies.chunk import TrainConfig

    config = TrainConfig(objective=objective)
    (obs, act), net, _ = _random_run(config)
    convolutions = conv_replay(objective, net, obs[: config.batch_size], act[: config.batch_size])
    convolutions(), convolutions(im2col_conv1d)  # warm-up
    own, unfolded = [], []
    for _ in range(repeats):
        own.append(_timed(lambda: [convolutions() for _ in range(steps)]))
        unfolded.append(_timed(lambda: [convolutions(im2col_conv1d) for _ in range(steps)]))
    return statistics.median(unfolded) / statistics.median(own)


def conv_bound(objective: str, steps: int = 20, repeats: int = 5) -> dict:
    """For the recipe's U-Net (float32, one thread): the median seconds of one training step
    (``fit``, ``steps`` steps per timing) and of its convolutions alone (``conv_replay``),
    timed in turn ``repeats`` times, and the FLOP of both (``torch.utils.flop_counter``)."""
    from minipusht.policies.chunk import TrainConfig
    from minipusht.policies.training import flop_per_step
    from toyexp.gcp.train import fit

    config = TrainConfig(objective=objective)
    (obs, act), net, kw = _random_run(config)
    convolutions = conv_replay(objective, net, obs[: config.batch_size], act[: config.batch_size])
    with FlopCounterMode(display=False) as counter:
        convolutions()
    timed = _optim(config, steps)
    fit(objective, net, (obs, act), timed, **kw)  # warm-up
    step_s, conv_s = [], []
    for _ in range(repeats):
        step_s.append(_timed(lambda: fit(objective, net, (obs, act), timed, **kw)) / steps)
        start = time.perf_counter()
        for _ in range(steps):
            convolutions()
        conv_s.append((time.perf_counter() - start) / steps)
    return {
        "calls": convolutions.calls,
        "step_s": statistics.median(step_s),
        "conv_s": statistics.median(conv_s),
        "step_flop": flop_per_step(config),
        "conv_flop": counter.get_total_flops(),
    }


def compiled_ratio(objective: str, steps: int = 40) -> float:
    """For the recipe's U-Net: seconds of a training step (loss, backward, Adam; one 256-row
    batch, one thread) with the network eager over the same with it ``torch.compile``d, the
    fusing of its normalisation, FiLM and activation work that a speed-up would try next
    (the compiled step's floats differ, so it is timed here, never trained with)."""
    from minipusht.policies.chunk import TrainConfig
    from toyexp.gcp import objectives

    config = TrainConfig(objective=objective)
    (obs, act), net, _ = _random_run(config)
    obs, act = obs[: config.batch_size], act[: config.batch_size]
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    loss = objectives.get(objective).loss

    def step(network: nn.Module) -> None:
        optimiser.zero_grad()
        loss(network, obs, act, generator=torch.Generator().manual_seed(0)).mean().backward()
        optimiser.step()

    compiled = torch.compile(net)
    seconds = []
    for network in (net, compiled):
        for _ in range(5):  # warm-up (the compiled network compiles here)
            step(network)
        seconds.append(_timed(lambda: [step(network) for _ in range(steps)]))  # noqa: B023
    return seconds[0] / seconds[1]


def print_throughput(quick: bool = False) -> None:
    """The machine, the peaks, ``training_roofline``'s rows with minutes per
    ``TrainConfig().steps`` steps, the bf16/fp32 ratios and the U-Net's ``conv_bound``."""
    from minipusht.policies.chunk import TrainConfig
    from toyexp.bench import _load_average, matmul_peak_gflops

    torch.set_num_threads(1)
    full = TrainConfig().steps
    peaks = {dtype: matmul_peak_gflops(dtype=dtype) for dtype in ("fp32", "bf16")}
    print(f"training throughput on {machine()}; one thread; 1-minute load {_load_average():.2f}")
    print(f"  matmul peak {peaks['fp32']:.3g} GFLOP/s in float32, {peaks['bf16']:.3g} in bfloat16")
    # Without native bfloat16 (AVX2) its matmul runs far below float32's and the bf16 rows
    # would take most of the run to say only that: they are skipped there.
    precisions = ("fp32", "bf16") if peaks["bf16"] >= peaks["fp32"] else ("fp32",)
    if "bf16" not in precisions:
        print("  bfloat16 rows skipped: its matmul peak is below float32's on this CPU")
    rows = training_roofline(50 if quick else 200, precisions)
    for row in rows:
        print(
            f"  {row['network']:23s} {row['steps_per_s']:6.1f} steps/s  "
            f"{row['gflop_per_step']:5.2f} GFLOP/step  {row['gflops']:5.1f} GFLOP/s  "
            f"({row['gflops'] / peaks[row['precision']]:4.0%} of its peak)  "
            f"{full / row['steps_per_s'] / 60:5.1f} min per {full} steps"
        )
    rate = {row["network"]: row["steps_per_s"] for row in rows}
    for objective in ("regression", "mip") if "bf16" in precisions else ():
        for net in ("MLP 256x4", "U-Net 16x2"):
            ratio = rate[f"{objective} {net} bf16"] / rate[f"{objective} {net} fp32"]
            print(f"  {objective} {net}: bf16 autocast {ratio:.2f}x the float32 steps/s")
    peak = peaks["fp32"] * 1e9
    print("  the U-Net's convolutions alone (same shapes and kernels, forward and backward),")
    print("  timed in turn with whole training steps:")
    for objective in ("regression", "mip"):
        b = conv_bound(objective, 10 if quick else 20, 3 if quick else 5)
        print(
            f"  {objective:10s} {b['calls']} convolutions at "
            f"{b['conv_flop'] / b['conv_s'] / peak:4.0%} of the peak, "
            f"{b['conv_flop'] / b['step_flop']:4.0%} of the step's FLOP, "
            f"{b['conv_s'] / b['step_s']:4.0%} of its time; the step at "
            f"{b['step_flop'] / b['step_s'] / peak:4.0%} of the peak, at most "
            f"{b['step_flop'] / b['conv_s'] / peak:4.0%} if all else cost nothing; as "
            f"unfold + matmul they take {im2col_ratio(objective, 5 if quick else 10):.2f}x the time"
        )
    for objective in ("regression", "mip"):
        ratio = compiled_ratio(objective, 10 if quick else 40)
        print(f"  {objective:10s} step with the network torch.compile'd: {ratio:.2f}x the steps/s")
