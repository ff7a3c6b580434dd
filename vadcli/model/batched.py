"""Many style networks trained as one batched problem: stacked weights and one Adam over them.

The M networks of a model (SEP / SEP-ALL's one per evaluation emotion, or an ensemble's K members)
share one architecture, so their parameters stack into tensors with a leading member axis,
``waypoint.weight`` (M, H1, F) and so on, and one forward pass (``stacked_forward``, einsum over the
member axis) evaluates all of them on one padded batch of trajectories. Each member sees its own
subset of that batch through a 0/1 weight per (member, trajectory), so SEP's networks, each trained on
its own emotion's queries, train together.

Members stay independent: the loss is the sum of the members' losses, so each member's gradient is its
own, and Adam works element by element (``StackedAdam`` is torch's Adam arithmetic, written out so that
a member that has converged can be frozen while the others go on). Each member has its own
convergence test (stop when its loss fell by less than ``tolerance`` over ``check_every`` iterations)
and its own iteration count; the iteration cap is shared. Results differ from training each network
alone only by floating-point rounding (a batched matrix product sums in another order).

Two back ends train the same problem: ``"compiled"`` (``vadcli.model.native_train``, the C kernel
``_train.c``: forward and backward by hand, the default wherever it was built) and ``"torch"`` (the
stacked einsum forward, autograd and ``StackedAdam`` below; torch is imported only for it). They agree
to rounding: the same loss, convergence rule, iteration caps and Adam arithmetic, summed in another
order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vadcli.model import native_train
from vadcli.model.network import Architecture, pad_arrays

if TYPE_CHECKING:
    import torch

WEIGHT_MATRICES = ("waypoint.weight", "hidden.weight", "head.weight")
"""The parameters the L1 penalty covers (not the biases)."""
TRUNK = ("waypoint.weight", "waypoint.bias", "hidden.weight", "hidden.bias")
"""Everything but the head: what a personal-head adaptation keeps from the prior."""


@dataclass(frozen=True)
class FitSettings:
    iterations: int
    learning_rate: float
    l1: float
    check_every: int
    tolerance: float
    anchor: float = 0.0
    """Weight of sum (theta - theta_anchor)^2 per member (0: no pull towards the anchor weights)."""
    trainable: tuple[str, ...] | None = None
    """Parameter names to train (None: all); the others keep their initial values."""
    backend: str = native_train.DEFAULT_BACKEND
    """``"compiled"`` (the C kernel) or ``"torch"``."""


@dataclass(frozen=True)
class MemberFit:
    """One member's outcome (the fields of ``ModelRecord.training['networks'][name]``)."""

    weights: dict[str, np.ndarray]
    iterations: int
    final_loss: float
    data_loss: float
    converged: bool
    """False: the member stopped at the iteration cap."""


def stack(architecture: Architecture, members: Sequence[Mapping[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    """Parameter name -> (M, ...) float64 tensor."""
    import torch

    return {
        name: torch.as_tensor(np.stack([np.asarray(m[name], dtype=np.float64) for m in members]))
        for name in architecture.parameter_shapes()
    }


def unstack(parameters: Mapping[str, torch.Tensor], member: int) -> dict[str, np.ndarray]:
    return {name: tensor[member].detach().numpy().copy() for name, tensor in parameters.items()}


def stacked_forward(
    parameters: Mapping[str, torch.Tensor], features: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """features (B, T, F) shared by all members or (M, B, T, F) one batch per member, mask (B, T) or
    (M, B, T) -> (M, B, 3) VAD, or (M, B, H2) for cost networks (no head).

    The same network as ``StyleNet.forward``, for every member at once.
    """
    import torch

    shared = features.dim() == 3
    h = torch.einsum("btf,mhf->mbth" if shared else "mbtf,mhf->mbth", features, parameters["waypoint.weight"])
    h = torch.nn.functional.elu(h + parameters["waypoint.bias"][:, None, None, :])
    member_mask = (mask[None] if shared else mask)[..., None]
    weights = member_mask.to(h.dtype)
    mean = (h * weights).sum(2) / weights.sum(2).clamp(min=1.0)
    masked = torch.where(member_mask, h, torch.full_like(h, -torch.inf))
    pooled = torch.logsumexp(masked, dim=2)
    z = torch.einsum("mbk,mhk->mbh", torch.cat([mean, pooled], -1), parameters["hidden.weight"])
    z = z + parameters["hidden.bias"][:, None, :]
    if "head.weight" not in parameters:
        return z
    out = torch.einsum("mbh,moh->mbo", torch.nn.functional.elu(z), parameters["head.weight"])
    return torch.tanh(out + parameters["head.bias"][:, None, :])


def member_batches(
    features: list[np.ndarray], targets: np.ndarray, sample_weights: np.ndarray
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each member's own trajectories, padded to the largest member's count: features (M, B', T, F),
    mask (M, B', T), targets (M, B', ...) and 0/1 weights (M, B') (padding rows weigh 0)."""
    import torch

    members = len(sample_weights)
    chosen = [np.flatnonzero(row) for row in sample_weights]
    rows = max(len(c) for c in chosen)
    longest = max(f.shape[0] for f in features)
    batch = np.zeros((members, rows, longest, features[0].shape[1]))
    mask = np.zeros((members, rows, longest), dtype=bool)
    picked = np.zeros((members, rows, *targets.shape[2:]))
    weights = np.zeros((members, rows))
    for m, indices in enumerate(chosen):
        for r, i in enumerate(indices):
            batch[m, r, : features[i].shape[0]] = features[i]
            mask[m, r, : features[i].shape[0]] = True
        mask[m, len(indices) :, 0] = True  # padding rows: one zero waypoint, finite output, weight 0
        picked[m, : len(indices)] = targets[m, indices]
        weights[m, : len(indices)] = sample_weights[m, indices]
    return torch.as_tensor(batch), torch.as_tensor(mask), torch.as_tensor(picked), torch.as_tensor(weights)


class StackedAdam:
    """torch.optim.Adam's arithmetic (betas 0.9 / 0.999, eps 1e-8) on stacked parameters, where a
    member whose ``active`` flag is False keeps its values (its moments are no longer used)."""

    def __init__(self, parameters: Mapping[str, torch.Tensor], learning_rate: float) -> None:
        import torch

        self.parameters = parameters
        self.learning_rate = learning_rate
        self.first = {name: torch.zeros_like(p) for name, p in parameters.items()}
        self.second = {name: torch.zeros_like(p) for name, p in parameters.items()}
        self.steps = 0

    def step(self, active: torch.Tensor, names: Sequence[str]) -> None:
        import torch

        self.steps += 1
        beta1, beta2, eps = 0.9, 0.999, 1e-8
        correction1 = 1 - beta1**self.steps
        correction2_sqrt = math.sqrt(1 - beta2**self.steps)
        step_size = self.learning_rate / correction1
        with torch.no_grad():
            for name in names:
                parameter = self.parameters[name]
                grad = parameter.grad
                assert grad is not None
                self.first[name].lerp_(grad, 1 - beta1)
                self.second[name].mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                denominator = (self.second[name].sqrt() / correction2_sqrt).add_(eps)
                update = self.first[name] / denominator * step_size
                keep = active.view(-1, *([1] * (parameter.dim() - 1)))
                parameter.sub_(torch.where(keep, update, torch.zeros_like(update)))


def fit_stacked(
    architecture: Architecture,
    initial: Sequence[Mapping[str, np.ndarray]],
    features: list[np.ndarray],
    targets: np.ndarray,
    sample_weights: np.ndarray,
    settings: FitSettings,
    *,
    anchor: Sequence[Mapping[str, np.ndarray]] | None = None,
    progress: object | None = None,
) -> tuple[list[MemberFit], float]:
    """Train M networks at once; returns each member's fit and the seconds the whole batch took.

    ``initial``: M weight dicts. ``features``: the B trajectories all members draw from.
    ``targets``: (M, B, 3) labels (kind "vad") or (M, B) cost labels (kind "cost").
    ``sample_weights``: (M, B), how often member m counts trajectory b (0: not at all; each row has
    data). ``anchor``: M weight dicts the ``settings.anchor`` penalty pulls towards (a prior model).
    ``progress`` advances by one per batched iteration (the compiled back end: a check's worth at a time).
    """
    members = len(initial)
    weights_np = np.asarray(sample_weights, dtype=np.float64)
    if weights_np.shape != (members, len(features)) or not np.all(weights_np.sum(1) > 0):
        raise ValueError("sample_weights must be (members, trajectories) with data for every member")
    targets_np = np.asarray(targets, dtype=np.float64)
    if settings.backend == "compiled":
        return _fit_compiled(
            architecture, initial, features, targets_np, weights_np, settings, anchor, progress
        )
    if settings.backend != "torch":
        raise ValueError(f"unknown training back end {settings.backend!r}")
    return _fit_torch(architecture, initial, features, targets_np, weights_np, settings, anchor, progress)


def _member_fits(
    weights: Sequence[dict[str, np.ndarray]],
    iterations: np.ndarray,
    final: np.ndarray,
    data_final: np.ndarray,
    cap: int,
) -> list[MemberFit]:
    return [
        MemberFit(
            weights=weights[m],
            iterations=int(iterations[m]),
            final_loss=float(final[m]),
            data_loss=float(data_final[m]),
            converged=int(iterations[m]) < cap,
        )
        for m in range(len(weights))
    ]


def _fit_compiled(
    architecture: Architecture,
    initial: Sequence[Mapping[str, np.ndarray]],
    features: list[np.ndarray],
    targets: np.ndarray,
    sample_weights: np.ndarray,
    settings: FitSettings,
    anchor: Sequence[Mapping[str, np.ndarray]] | None,
    progress: object | None,
) -> tuple[list[MemberFit], float]:
    """``fit_stacked`` in the C kernel: every member on the one padded batch, skipping the
    trajectories its weights leave out, run a check's worth of iterations per call."""
    start = time.perf_counter()
    padded, mask = pad_arrays(features)
    batch = native_train.Batch.of(padded, mask, sample_weights, targets)
    state = native_train.FitState.start(native_train.flatten(architecture, initial))
    pull = settings.anchor if anchor is not None else 0.0
    anchors = native_train.flatten(architecture, anchor) if anchor is not None and pull > 0 else None
    cap, reached = settings.iterations, 0
    while reached < cap and state.active.any():
        native_train.fit_until(
            architecture,
            state,
            batch,
            until=min(cap, reached + settings.check_every),
            cap=cap,
            learning_rate=settings.learning_rate,
            l1=settings.l1,
            check_every=settings.check_every,
            tolerance=settings.tolerance,
            anchor=anchors,
            pull=pull if anchors is not None else 0.0,
            trainable=settings.trainable,
        )
        now = int(state.iterations.max())
        if progress is not None and now > reached:
            progress.advance(now - reached)  # type: ignore[attr-defined]
        reached = min(cap, reached + settings.check_every)
    weights = [native_train.unflatten(architecture, row) for row in state.params]
    fits = _member_fits(weights, state.iterations, state.loss, state.data, cap)
    return fits, time.perf_counter() - start


def _fit_torch(
    architecture: Architecture,
    initial: Sequence[Mapping[str, np.ndarray]],
    features: list[np.ndarray],
    targets_np: np.ndarray,
    weights_np: np.ndarray,
    settings: FitSettings,
    anchor: Sequence[Mapping[str, np.ndarray]] | None,
    progress: object | None,
) -> tuple[list[MemberFit], float]:
    """``fit_stacked`` in torch: stacked einsum forward, autograd and ``StackedAdam``."""
    import torch

    members = len(initial)
    if np.all(weights_np == weights_np[:1]):  # every member on the same trajectories: one batch
        padded, padded_mask = pad_arrays(features)
        batch, mask = torch.as_tensor(padded), torch.as_tensor(padded_mask)
        y, w = torch.as_tensor(targets_np), torch.as_tensor(weights_np)
    else:  # SEP: each member on its own emotion's queries, no work on the others'
        batch, mask, y, w = member_batches(features, targets_np, weights_np)
    shared = batch.dim() == 3
    counts = w.sum(1)
    parameters = stack(architecture, initial)
    names = list(parameters) if settings.trainable is None else list(settings.trainable)
    for name in names:
        parameters[name].requires_grad_(True)
    anchors = stack(architecture, anchor) if anchor is not None and settings.anchor > 0 else None
    optimiser = StackedAdam(parameters, settings.learning_rate)
    active = torch.ones(members, dtype=torch.bool)
    last_check = torch.full((members,), math.inf, dtype=torch.float64)
    iterations = np.zeros(members, dtype=int)
    final = np.full(members, math.inf)
    data_final = np.full(members, math.inf)
    kind_vad = architecture.kind == "vad"
    start = time.perf_counter()
    for iteration in range(1, settings.iterations + 1):
        # Only the members still training are evaluated (a converged one costs nothing more).
        running = active.numpy().copy()
        index = torch.as_tensor(np.flatnonzero(running))
        every = bool(running.all())
        own = parameters if every else {n: t[index] for n, t in parameters.items()}
        if every:
            x, x_mask, y_m, w_m, count_m = batch, mask, y, w, counts
        else:
            x, x_mask = (batch, mask) if shared else (batch[index], mask[index])
            y_m, w_m, count_m = y[index], w[index], counts[index]
        out = stacked_forward(own, x, x_mask)
        per_sample = ((out - y_m) ** 2).mean(-1) if kind_vad else ((out**2).mean(-1) - y_m) ** 2
        data = (per_sample * w_m).sum(1) / count_m
        l1 = sum(own[n].abs().flatten(1).sum(1) for n in WEIGHT_MATRICES if n in own)
        loss = data + settings.l1 * l1
        if anchors is not None:
            pull = sum(
                ((own[n] - (anchors[n] if every else anchors[n][index])) ** 2).flatten(1).sum(1)
                for n in names
            )
            loss = loss + settings.anchor * pull
        for name in names:
            parameters[name].grad = None
        loss.sum().backward()
        optimiser.step(active, names)
        values = torch.full((members,), math.inf, dtype=torch.float64)
        values[index] = loss.detach()
        final[running] = loss.detach().numpy()
        data_final[running] = data.detach().numpy()
        iterations[running] = iteration
        if progress is not None:
            progress.advance()  # type: ignore[attr-defined]
        if iteration % settings.check_every == 0:
            stalled = values > last_check * (1.0 - settings.tolerance)
            active = active & ~stalled
            last_check = torch.where(active, values, last_check)
            if not bool(active.any()):
                break
    seconds = time.perf_counter() - start
    weights = [unstack(parameters, m) for m in range(members)]
    return _member_fits(weights, iterations, final, data_final, settings.iterations), seconds
