"""SharedStepAdam: bit for bit torch's fused Adam, and its state dict loads into either optimiser."""

from __future__ import annotations

import pytest
import torch

from rgl_agent.training.shared_step_adam import SharedStepAdam, shared_step_adam_supported

pytestmark = pytest.mark.skipif(not shared_step_adam_supported(), reason="this torch has no fused CPU Adam")

#: parameter shapes of MP-RGL's update (sizes that are and are not multiples of the kernel's vector width)
SHAPES = [(64, 9), (64,), (32, 64), (32,), (32, 32), (100, 32), (100,), (100, 100), (1, 100), (1,), (5, 64), (5,)]


def _params(seed: int) -> list[torch.nn.Parameter]:
    g = torch.Generator().manual_seed(seed)
    return [torch.nn.Parameter(torch.randn(s, generator=g)) for s in SHAPES]


def _grads(g: torch.Generator, step: int) -> list[torch.Tensor]:
    """Gradients of mixed magnitudes (1e-8 to 10), one of them all zero every third step."""
    out = [torch.randn(s, generator=g) * 10.0 ** float(torch.randint(-8, 2, (), generator=g)) for s in SHAPES]
    if step % 3 == 0:
        out[3].zero_()
    return out


def _run(opt: torch.optim.Optimizer, params, steps: range, seed: int = 1) -> None:
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps.start):  # the same gradient stream when a run continues at steps.start
        _grads(g, 0)
    for k in steps:
        for p, gr in zip(params, _grads(g, k)):
            p.grad = gr
        if k == 40:  # a learning-rate switch, as from IL to RL
            for group in opt.param_groups:
                group["lr"] = 3e-4
        opt.step()


def test_shared_step_adam_steps_bit_for_bit_as_torch_fused_adam():
    ref, ours = _params(0), _params(0)
    _run(torch.optim.Adam(ref, lr=1e-3, fused=True), ref, range(80))
    _run(SharedStepAdam(ours, lr=1e-3), ours, range(80))
    for a, b in zip(ref, ours):
        assert torch.equal(a, b)


def test_state_dict_round_trips_between_shared_step_adam_and_torch_adam():
    """Saved mid-run by either optimiser and loaded by the other, the continued runs equal the
    uninterrupted torch Adam run bit for bit; the saved state has one step tensor per parameter."""
    ref = _params(0)
    _run(torch.optim.Adam(ref, lr=1e-3, fused=True), ref, range(60))
    for first, second in ((SharedStepAdam, torch.optim.Adam), (torch.optim.Adam, SharedStepAdam)):
        ps = _params(0)
        make = {SharedStepAdam: lambda p: SharedStepAdam(p, lr=1e-3),
                torch.optim.Adam: lambda p: torch.optim.Adam(p, lr=1e-3, fused=True)}
        opt = make[first](ps)
        _run(opt, ps, range(30))
        sd = opt.state_dict()
        steps = [st["step"] for st in sd["state"].values()]
        assert len({id(s) for s in steps}) == len(ps) and all(float(s) == 30 for s in steps)
        opt2 = make[second](ps)
        opt2.load_state_dict(sd)
        _run(opt2, ps, range(30, 60))
        for a, b in zip(ref, ps):
            assert torch.equal(a, b), f"{first.__name__} -> {second.__name__}"


def test_state_dict_before_the_first_step_loads_as_a_fresh_optimiser():
    ref, ours = _params(0), _params(0)
    _run(torch.optim.Adam(ref, lr=1e-3, fused=True), ref, range(10))
    opt = SharedStepAdam(ours, lr=1e-3)
    opt.load_state_dict(torch.optim.Adam(_params(0), lr=1e-3, fused=True).state_dict())
    _run(opt, ours, range(10))
    for a, b in zip(ref, ours):
        assert torch.equal(a, b)


def test_a_parameter_without_gradient_raises_naming_it():
    ps = _params(0)
    opt = SharedStepAdam(ps, lr=1e-3)
    for p in ps:
        p.grad = torch.zeros_like(p)
    ps[2].grad = None
    with pytest.raises(ValueError, match=r"parameter\(s\) \[2\] have no gradient"):
        opt.step()


def test_unequal_step_counts_in_a_loaded_state_raise():
    ps = _params(0)
    opt = torch.optim.Adam(ps, lr=1e-3, fused=True)
    _run(opt, ps, range(3))
    sd = opt.state_dict()
    sd["state"][0]["step"] = torch.tensor(7.0)
    with pytest.raises(ValueError, match="step counts differ"):
        SharedStepAdam(ps, lr=1e-3).load_state_dict(sd)
