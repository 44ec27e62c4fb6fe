"""Adam with one shared step counter: torch's fused CPU Adam kernel called directly, once per step.

``torch.optim.Adam(fused=True)`` runs one fused kernel over all parameters, but around it each
step pays per-parameter Python work: building the lists of parameters and state, grouping them by
device and dtype, and incrementing one step tensor per parameter (``_foreach_add_`` falls back to
one op per tensor on the CPU). :class:`SharedStepAdam` builds the lists once and keeps one step
counter for all parameters (they are all stepped together), so a step is one increment and one
``torch._fused_adam_`` call with the same tensors and arguments as torch's Adam passes it: the
result is bit for bit the one of ``torch.optim.Adam(fused=True)``
(``tests/rgl_agent/training/test_shared_step_adam.py``).

The state dict has ``torch.optim.Adam``'s layout (per parameter ``step``, ``exp_avg``,
``exp_avg_sq``), so checkpoints load into either optimiser.
"""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

__all__ = ["SharedStepAdam", "shared_step_adam_supported"]


def shared_step_adam_supported() -> bool:
    """Whether this torch has the fused CPU Adam kernel that :class:`SharedStepAdam` calls."""
    return hasattr(torch, "_fused_adam_")


class SharedStepAdam(torch.optim.Adam):
    """``torch.optim.Adam(params, lr, fused=True)`` (no weight decay, no amsgrad), stepped with one
    step counter shared by every parameter (see the module docstring).

    One parameter group of float32 CPU parameters. Every parameter needs a gradient at every
    step: a ``None`` gradient raises (torch's Adam would skip that parameter and its counter,
    which one shared counter cannot express)."""

    def __init__(self, params: Iterable[nn.Parameter], lr: float) -> None:
        params = list(params)
        if not params:
            raise ValueError("SharedStepAdam needs at least one parameter, got none")
        super().__init__(params, lr=lr, fused=True)
        bad = [i for i, p in enumerate(params) if p.dtype != torch.float32 or p.device.type != "cpu"]
        if bad:
            raise ValueError(f"SharedStepAdam takes float32 CPU parameters only; parameter(s) {bad} are not")
        self._params = params
        self._step = torch.zeros(())
        self._exp_avgs: list[torch.Tensor] = []
        self._exp_avg_sqs: list[torch.Tensor] = []

    # ------------------------------------------------------------------ state
    def _bind_state(self, exp_avgs: list[torch.Tensor], exp_avg_sqs: list[torch.Tensor]) -> None:
        """Every parameter's Adam state: its moments and the shared step counter."""
        self._exp_avgs, self._exp_avg_sqs = exp_avgs, exp_avg_sqs
        for p, m, v in zip(self._params, exp_avgs, exp_avg_sqs):
            self.state[p] = {"step": self._step, "exp_avg": m, "exp_avg_sq": v}

    def state_dict(self) -> dict:
        sd = super().state_dict()
        # one counter is shared in memory; the saved state gets one per parameter, as torch's Adam has
        # (new dicts: the packed state's dicts are self.state's own)
        sd["state"] = {k: {**st, "step": st["step"].clone()} for k, st in sd["state"].items()}
        return sd

    def load_state_dict(self, state_dict: dict) -> None:
        super().load_state_dict(state_dict)  # validates the groups; self.state now holds copies
        loaded = [self.state.get(p) for p in self._params]
        if not any(loaded):  # saved before the first step
            self.state.clear()
            self._step.zero_()
            self._exp_avgs, self._exp_avg_sqs = [], []
            return
        if not all(loaded):
            raise ValueError("SharedStepAdam: the optimiser state has moments for some parameters only; "
                             "all or none are valid")
        steps = sorted({float(s["step"]) for s in loaded})
        if len(steps) != 1:
            raise ValueError(f"SharedStepAdam: the parameters' Adam step counts differ ({steps}); "
                             "one count shared by all is valid")
        self._step.fill_(steps[0])
        self._bind_state([s["exp_avg"] for s in loaded], [s["exp_avg_sq"] for s in loaded])

    # ------------------------------------------------------------------ step
    @torch.no_grad()
    def step(self, closure=None):  # type: ignore[override]
        """One Adam step on every parameter (``closure`` is not supported)."""
        if closure is not None:
            raise ValueError("SharedStepAdam.step takes no closure, got one")
        grads = [p.grad for p in self._params]
        if any(gr is None for gr in grads):
            missing = [i for i, gr in enumerate(grads) if gr is None]
            raise ValueError(f"SharedStepAdam: parameter(s) {missing} have no gradient; every parameter needs one")
        if not self._exp_avgs:  # torch's Adam creates its state at the first step, as zeros
            self._bind_state([torch.zeros_like(p, memory_format=torch.preserve_format) for p in self._params],
                             [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self._params])
        group = self.param_groups[0]
        beta1, beta2 = group["betas"]
        self._step += 1
        torch._fused_adam_(self._params, grads, self._exp_avgs, self._exp_avg_sqs, [], [self._step] * len(grads),
                           amsgrad=False, lr=float(group["lr"]), beta1=float(beta1), beta2=float(beta2),
                           weight_decay=float(group["weight_decay"]), eps=float(group["eps"]), maximize=False)
        return None
