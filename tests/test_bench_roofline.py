"""The bench's convolution bound replays exactly the convolution work of a training step."""

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from minipusht.bench_roofline import conv_replay, machine
from toyexp.gcp import nets, objectives


def _tiny():
    """A seeded tiny U-Net and a batch of the Push-T shapes: obs (4, 6), act (4, 8, 2)."""
    torch.manual_seed(0)
    net = nets.TemporalUNet(6, (8, 2), hidden=8, depth=2)
    gen = torch.Generator().manual_seed(0)
    return net, torch.randn(4, 6, generator=gen), torch.randn(4, 8, 2, generator=gen)


def _step_conv_flop(objective: str, net, obs, act) -> int:
    """FLOP of the convolution operators (forward and backward) in one loss + backward."""
    with FlopCounterMode(display=False) as counter:
        losses = objectives.get(objective).loss(
            net, obs, act, generator=torch.Generator().manual_seed(0)
        )
        losses.mean().backward()  # per-sample losses (B,), averaged as fit does
    counts = counter.get_flop_counts()["Global"]
    return sum(flop for op, flop in counts.items() if "convolution" in str(op))


@pytest.mark.parametrize("objective", ["regression", "mip"])
def test_conv_replay_does_the_steps_convolution_work(objective):
    net, obs, act = _tiny()
    replay = conv_replay(objective, net, obs, act)
    with FlopCounterMode(display=False) as counter:
        replay()
    assert counter.get_total_flops() == _step_conv_flop(objective, net, obs, act) > 0
    convs = sum(isinstance(m, (torch.nn.Conv1d, torch.nn.ConvTranspose1d)) for m in net.modules())
    assert replay.calls == convs * (2 if objective == "mip" else 1)  # MIP: two network calls
    assert not any(m._forward_hooks for m in net.modules())  # the recording hooks are gone


def test_machine_names_the_cpu_capability():
    assert torch.backends.cpu.get_cpu_capability() in machine()
