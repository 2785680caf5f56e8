"""The bench's convolution bound replays exactly the convolution work of a training step."""

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from minipusht.bench_roofline import conv_replay, im2col_conv1d, machine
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


@pytest.mark.parametrize("padding, stride, bias", [(2, 1, True), (0, 1, False), (1, 2, True)])
def test_im2col_conv1d_is_the_modules_convolution(padding, stride, bias):
    """The bench's alternative kernel computes what the module does, forward and backward
    (the U-Net's paddings and strides), so its timing compares like with like."""
    torch.manual_seed(0)
    module = torch.nn.Conv1d(3, 4, 2 * padding + 1, stride=stride, padding=padding, bias=bias)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(5, 3, 8, generator=gen, requires_grad=True)
    mine = im2col_conv1d(module, x)
    reference = module(x)
    assert mine.shape == reference.shape
    torch.testing.assert_close(mine, reference)  # float32 sums in another order: default rtol
    grad = torch.randn(reference.shape, generator=gen)
    (theirs_x,) = torch.autograd.grad(reference, x, grad)
    (mine_x,) = torch.autograd.grad(im2col_conv1d(module, x), x, grad)
    torch.testing.assert_close(mine_x, theirs_x)


def test_machine_names_the_cpu_capability():
    assert torch.backends.cpu.get_cpu_capability() in machine()
