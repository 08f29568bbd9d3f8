"""Adam on one flat buffer: a network's parameters, their gradients and Adam's moments each in one tensor.

On the lane-switch Q-network (six tensors, 73k numbers) a DQN update does little arithmetic, and
``torch.optim.Adam.step`` spent three quarters of its time outside its fused kernel (hooks, per-tensor
state, step counters), and the gradient clipping a pass per tensor (``bench/learner_throughput.py``).
:func:`flatten_parameters` makes every parameter a view of one contiguous tensor, so the norm, the
clipping, the Adam step and the target network's refresh are each one kernel over that tensor.

:class:`FlatAdam` runs torch's own fused Adam kernel (``torch._fused_adam_``), the arithmetic
``torch.optim.Adam(fused=True)`` runs, and its ``state_dict`` is ``torch.optim.Adam``'s: one
entry per parameter, so resume states of either load into the other (``tests/learner/dqn/test_flat_adam.py``).

    >>> net = torch.nn.Linear(3, 2)
    >>> flat = flatten_parameters(list(net.parameters()))
    >>> flat.numel(), net.weight.data_ptr() == flat.data_ptr()
    (8, True)
"""

from __future__ import annotations

import torch

__all__ = ["flatten_parameters", "FlatAdam"]


def flatten_parameters(params: list[torch.Tensor]) -> torch.Tensor:
    """One contiguous tensor holding ``params``' values, each parameter becoming a view of its slice."""
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    for p, view in zip(params, _views(flat, params)):
        p.data = view
    return flat


def _views(flat: torch.Tensor, like: list[torch.Tensor]) -> list[torch.Tensor]:
    out, offset = [], 0
    for p in like:
        out.append(flat[offset:offset + p.numel()].view(p.shape))
        offset += p.numel()
    return out


class FlatAdam:
    """Adam (Kingma & Ba 2015; torch's defaults, no weight decay) over parameters packed into one buffer.

    Each parameter's ``.grad`` is a view of one flat gradient buffer, which the hand-written TD gradient
    writes into directly; a ``.grad`` that autograd replaced is copied back in before the step.
    """

    def __init__(self, params: list[torch.nn.Parameter], lr: float, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8):
        self.params = list(params)
        self.flat = flatten_parameters(self.params)
        self.grad = torch.zeros_like(self.flat)
        self.grads = _views(self.grad, self.params)
        for p, g in zip(self.params, self.grads):
            p.grad = g
        self.exp_avg, self.exp_avg_sq = torch.zeros_like(self.flat), torch.zeros_like(self.flat)
        self.step_count = torch.tensor(0.0)
        self.param_groups = [{"lr": lr, "betas": tuple(betas), "eps": eps}]

    def zero_grad(self) -> None:
        self.grad.zero_()
        for p, g in zip(self.params, self.grads):
            p.grad = g

    def _gather_grads(self) -> None:
        for p, g in zip(self.params, self.grads):
            if p.grad is not g:
                g.zero_() if p.grad is None else g.copy_(p.grad)
                p.grad = g

    @torch.no_grad()
    def clip_grad_norm(self, max_norm: float) -> float:
        """``torch.nn.utils.clip_grad_norm_``'s arithmetic on the flat gradient: its global L2 norm (returned,
        before clipping) scaled down to ``max_norm`` when it is more; a norm within it is left as it is
        (torch multiplies by 1.0, which changes no number)."""
        self._gather_grads()
        total = float(torch.linalg.vector_norm(self.grad))
        scale = max_norm / (total + 1e-6)
        if scale < 1.0:
            self.grad.mul_(scale)
        return total

    @torch.no_grad()
    def step(self) -> None:
        """One Adam step: torch's fused kernel, called as ``torch.optim.adam.adam(..., fused=True)`` calls it
        (the step counter first, then ``torch._fused_adam_``) without that function's per-call grouping of
        tensors by device and dtype, which took a third of the step's time here on a single flat buffer."""
        self._gather_grads()
        group = self.param_groups[0]
        beta1, beta2 = group["betas"]
        self.step_count.add_(1)
        torch._fused_adam_([self.flat], [self.grad], [self.exp_avg], [self.exp_avg_sq], [], [self.step_count],
                           amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0,
                           eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)

    def state_dict(self) -> dict:
        """In ``torch.optim.Adam``'s form: per parameter index its step and moments (views; callers copy)."""
        if float(self.step_count) == 0:
            state = {}
        else:
            state = {i: {"step": self.step_count.clone(), "exp_avg": m, "exp_avg_sq": v}
                     for i, (m, v) in enumerate(zip(_views(self.exp_avg, self.params),
                                                    _views(self.exp_avg_sq, self.params)))}
        group = self.param_groups[0]
        return {"state": state, "param_groups": [{
            "lr": group["lr"], "betas": group["betas"], "eps": group["eps"], "weight_decay": 0, "amsgrad": False,
            "maximize": False, "foreach": None, "capturable": False, "differentiable": False, "fused": True,
            "decoupled_weight_decay": False, "params": list(range(len(self.params)))}]}

    def load_state_dict(self, sd: dict) -> None:
        """A state from :meth:`state_dict` or from ``torch.optim.Adam`` over the same parameters."""
        groups = sd["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError(f"an optimizer state for {sum(len(g['params']) for g in groups)} parameters in "
                             f"{len(groups)} groups cannot load into FlatAdam over {len(self.params)} parameters")
        group = groups[0]
        for key, wanted in (("weight_decay", 0), ("amsgrad", False), ("maximize", False)):
            if group.get(key, wanted) != wanted:
                raise ValueError(f"an Adam state with {key}={group[key]!r} cannot load into FlatAdam "
                                 f"(which has {key}={wanted!r})")
        per_param = [sd["state"].get(i) for i in group["params"]]
        if any(s is None for s in per_param) and any(s is not None for s in per_param):
            raise ValueError("this Adam state has moments for some of its parameters and not for others")
        steps = {float(s["step"]) for s in per_param if s is not None}
        if len(steps) > 1:
            raise ValueError(f"the parameters of this Adam state took different numbers of steps: {sorted(steps)}")
        for p, per, m, v in zip(self.params, per_param, _views(self.exp_avg, self.params),
                                _views(self.exp_avg_sq, self.params)):
            if per is None:
                m.zero_()
                v.zero_()
                continue
            if tuple(per["exp_avg"].shape) != tuple(p.shape):
                raise ValueError(f"an Adam moment of shape {tuple(per['exp_avg'].shape)} cannot load into a "
                                 f"parameter of shape {tuple(p.shape)}")
            m.copy_(per["exp_avg"])
            v.copy_(per["exp_avg_sq"])
        self.step_count.fill_(steps.pop() if steps else 0.0)
        self.param_groups = [{"lr": group["lr"], "betas": tuple(group["betas"]), "eps": group["eps"]}]
