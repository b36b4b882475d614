"""Optimizer and learning-rate schedule of the training recipe: AdamW and a linear one-cycle schedule.

The schedule is PyTorch's ``OneCycleLR(anneal_strategy="linear", cycle_momentum=False)`` as
RAFT-Stereo uses it, written in closed form so that it also works for runs of a handful of steps
(where PyTorch's divides by zero) and so that its state is plain numbers (saved as JSON).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn
from torch.optim.lr_scheduler import LRScheduler

__all__ = ["OneCycleLinearLR", "build_optimizer", "one_cycle_linear_lr"]


def one_cycle_linear_lr(
    step: int,
    total_steps: int,
    max_lr: float,
    pct_start: float = 0.01,
    div_factor: float = 25.0,
    final_div_factor: float = 1e4,
) -> float:
    r"""Learning rate of step ``step`` (0-based) of a linear one-cycle schedule.

    It rises linearly from $\eta_0 = \eta_{max} / \text{div\_factor}$ at step 0 to
    $\eta_{max}$ at step $p T - 1$, then falls linearly to
    $\eta_0 / \text{final\_div\_factor}$ at step $T - 1$ (and stays there), for
    $T$ = ``total_steps`` and $p$ = ``pct_start``. These are PyTorch's ``OneCycleLR``
    breakpoints; a warm-up shorter than one step starts on the falling branch.

    Args:
        step: the step index, 0-based.
        total_steps: $T$, at least 1.
        max_lr: the peak $\eta_{max}$.
        pct_start: the warm-up fraction $p$.
        div_factor: ratio of the peak to the initial rate.
        final_div_factor: ratio of the initial to the final rate.

    Returns:
        The learning rate.

    Examples:
        >>> round(one_cycle_linear_lr(0, 1000, 2e-4), 12)  # 2e-4 / 25
        8e-06
        >>> round(one_cycle_linear_lr(9, 1000, 2e-4), 12)  # the peak, at step 0.01 * 1000 - 1
        0.0002
    """
    initial = max_lr / div_factor
    final = initial / final_div_factor
    warm_end = pct_start * total_steps - 1.0
    end = total_steps - 1.0
    if step <= warm_end:
        start_step, end_step, start_lr, end_lr = 0.0, warm_end, initial, max_lr
    else:
        start_step, end_step, start_lr, end_lr = warm_end, end, max_lr, final
    span = end_step - start_step
    pct = 1.0 if span <= 0 else min(max((step - start_step) / span, 0.0), 1.0)
    return start_lr + (end_lr - start_lr) * pct


class OneCycleLinearLR(LRScheduler):
    """Scheduler form of `one_cycle_linear_lr`, applied to every parameter group.

    Args:
        optimizer: the optimizer.
        max_lr: the peak learning rate.
        total_steps: the steps of the whole run.
        pct_start: the warm-up fraction.
        div_factor: ratio of the peak to the initial rate.
        final_div_factor: ratio of the initial to the final rate.
        last_epoch: the index of the last step taken (``-1`` for a fresh run).

    Examples:
        >>> opt = torch.optim.AdamW(nn.Linear(2, 2).parameters(), lr=2e-4)
        >>> sched = OneCycleLinearLR(opt, max_lr=2e-4, total_steps=100, pct_start=0.1)
        >>> round(sched.get_last_lr()[0], 10)
        8e-06
    """

    def __init__(
        self,
        optimizer: torch.optim.Optimizer,
        max_lr: float,
        total_steps: int,
        pct_start: float = 0.01,
        div_factor: float = 25.0,
        final_div_factor: float = 1e4,
        last_epoch: int = -1,
    ) -> None:
        if total_steps < 1:
            raise ValueError(f"OneCycleLinearLR: expected total_steps >= 1, got {total_steps}")
        self.max_lr = float(max_lr)
        self.total_steps = int(total_steps)
        self.pct_start = float(pct_start)
        self.div_factor = float(div_factor)
        self.final_div_factor = float(final_div_factor)
        super().__init__(optimizer, last_epoch)

    def get_lr(self) -> list[float]:  # type: ignore[override]
        """The learning rate of every parameter group at the current step."""
        lr = one_cycle_linear_lr(
            self.last_epoch, self.total_steps, self.max_lr, self.pct_start, self.div_factor, self.final_div_factor
        )
        return [lr for _ in self.optimizer.param_groups]


def build_optimizer(
    model: nn.Module, lr: float, weight_decay: float, betas: tuple[float, float], eps: float
) -> torch.optim.AdamW:
    """AdamW over the model's trainable parameters.

    Examples:
        >>> opt = build_optimizer(nn.Linear(2, 2), lr=2e-4, weight_decay=1e-5, betas=(0.9, 0.999), eps=1e-8)
        >>> opt.param_groups[0]["betas"]
        (0.9, 0.999)
    """
    params: list[Any] = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise ValueError("build_optimizer: the model has no trainable parameters")
    return torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay, betas=betas, eps=eps)
