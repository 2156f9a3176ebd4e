"""torch.optim.Adam driven directly: the fused kernel without `step()`'s per-call Python, and without the import of
torch._dynamo that torch.optim makes on first use (~2 s of every training process's start)."""

from __future__ import annotations

import torch
from torch.optim import Optimizer

# Decorated with torch._disable_dynamo, which imports torch._dynamo at the first call (`step()` always imports it).
_DYNAMO_EXCLUDED_METHODS = ("add_param_group", "state_dict", "load_state_dict", "zero_grad")


def skip_dynamo_import() -> None:
    """Keep torch.optim from importing torch._dynamo: its optimisers import it on first use only to exclude their
    own methods from torch.compile. A training process never compiles, so mark those methods as already excluded
    (the wrapper then calls them directly). Call only in processes that never use torch.compile: compiled code that
    calls these methods would be traced into them. A torch without the marker simply imports dynamo as before."""
    for name in _DYNAMO_EXCLUDED_METHODS:
        undecorated = getattr(getattr(Optimizer, name), "__wrapped__", None)
        if undecorated is not None:
            setattr(undecorated, "__dynamo_disable", undecorated)


def make_adam_state(optim: torch.optim.Adam) -> None:
    """Make a fused Adam's state now, as its first `step()` would: the direct kernel calls need it from the first
    update."""
    for p in optim.param_groups[0]["params"]:
        optim.state[p] = {"step": torch.tensor(0.0, dtype=torch.float32), "exp_avg": torch.zeros_like(p),
                          "exp_avg_sq": torch.zeros_like(p)}


def adam_step(optim: torch.optim.Adam, grads: list[torch.Tensor]) -> None:
    """`optim.step()` with these gradients, calling the fused kernel directly.

    Same arithmetic and the same optimiser state as `step()` (so checkpoints are unchanged), without its ~0.2 ms of
    per-call Python (hooks, grouping, checks), which is a tenth of a small-network SAC update. One parameter group,
    fused, no weight decay/amsgrad/maximize (what `SAC` and the discriminator build), state made by `make_adam_state`.
    """
    group = optim.param_groups[0]
    states = [optim.state[p] for p in group["params"]]
    steps = [s["step"] for s in states]
    torch._foreach_add_(steps, 1)
    beta1, beta2 = group["betas"]
    # Flush denormals to zero in this kernel only: a dead unit's first moment decays by beta1 = 0.9 a step into the
    # denormal range within ~800 steps, and denormal arithmetic is ~100x slower (seen: a 2.3 ms Adam step instead of
    # 0.13 ms at [256, 256]). Zero instead of < 1.2e-38 changes no update. (smm-studio never enables it globally.)
    torch.set_flush_denormal(True)
    try:
        torch._fused_adam_(group["params"], grads, [s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states],
                           [], steps, amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0,
                           eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)
    finally:
        torch.set_flush_denormal(False)
