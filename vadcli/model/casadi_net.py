"""The style network as CasADi expressions of the same weights as the torch ``StyleNet``.

The weights enter as one flat *parameter* vector, so an NLP that contains the network is built once and
re-solved when the network is retrained. Flat order (``flatten_weights``): the arrays of
``Architecture.parameter_shapes()`` in that order (``waypoint.weight``, ``waypoint.bias``,
``hidden.weight``, ``hidden.bias``, then for kind "vad" ``head.weight``, ``head.bias``), each in C
(row-major) order.

The formula is ``StyleNet.forward`` for one unpadded trajectory: ``h_n = elu(W_w x_n + b_w)``, pool
``[mean_n h_n, logsumexp_n h_n]`` (logsumexp shifted by its maximum, so it never overflows), ``z =
W_h pool + b_h``; kind "vad": ``f = tanh(W_o elu(z) + b_o)`` and cost ``mean_d (f_d - e_d)^2``; kind
"cost": cost ``mean(z^2)``. The building blocks (``waypoint_hidden``, ``output_from_pool``,
``cost_from_output``) are public so an optimiser can lift the pooling into its own variables.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model.network import Architecture

Symbolic = Any
"""A CasADi SX or MX expression."""


def weight_count(architecture: Architecture) -> int:
    return int(sum(np.prod(shape) for shape in architecture.parameter_shapes().values()))


def flatten_weights(architecture: Architecture, weights: dict[str, np.ndarray]) -> np.ndarray:
    """The weights as one float64 vector in the documented order (module docstring)."""
    shapes = architecture.parameter_shapes()
    if set(weights) != set(shapes):
        raise InvalidInputError(
            f"network weights {sorted(weights)} do not match the architecture's {sorted(shapes)}"
        )
    parts = []
    for name, shape in shapes.items():
        array = np.asarray(weights[name], dtype=np.float64)
        if array.shape != shape:
            raise InvalidInputError(f"weight {name} has shape {array.shape}, expected {shape}")
        parts.append(array.reshape(-1))
    return np.concatenate(parts)


def unflatten_weights(architecture: Architecture, flat: Symbolic) -> dict[str, Symbolic]:
    """Split a flat (symbolic or numeric) vector into matrices shaped as in torch."""
    out: dict[str, Symbolic] = {}
    start = 0
    for name, shape in architecture.parameter_shapes().items():
        size = int(np.prod(shape))
        block = flat[start : start + size]
        if len(shape) == 2:
            # C order in the flat vector; CasADi reshapes column-major, hence the transpose.
            block = ca.reshape(block, shape[1], shape[0]).T
        out[name] = block
        start += size
    return out


def elu(x: Symbolic) -> Symbolic:
    """ELU with alpha = 1; the exponential only ever sees non-positive numbers."""
    return ca.if_else(x > 0, x, ca.exp(ca.fmin(x, 0)) - 1)


def waypoint_hidden(architecture: Architecture, features: Symbolic, weights: dict[str, Symbolic]) -> Symbolic:
    """h (H1, N): the per-waypoint layer on features (N, F)."""
    del architecture
    count = features.shape[0]
    return elu(
        ca.mtimes(weights["waypoint.weight"], features.T) + ca.repmat(weights["waypoint.bias"], 1, count)
    )


def pool(hidden: Symbolic) -> Symbolic:
    """(2 H1,): [mean over waypoints, stable logsumexp over waypoints] of h (H1, N)."""
    count = hidden.shape[1]
    mean = ca.sum2(hidden) / count
    rows = [ca.logsumexp(hidden[i, :].T) for i in range(hidden.shape[0])]
    return ca.vertcat(mean, *rows)


def output_from_pool(architecture: Architecture, pooled: Symbolic, weights: dict[str, Symbolic]) -> Symbolic:
    """The network output from the pooled vector: VAD (3,) for kind "vad", o (H2,) for kind "cost"."""
    z = ca.mtimes(weights["hidden.weight"], pooled) + weights["hidden.bias"]
    if architecture.kind == "cost":
        return z
    return ca.tanh(ca.mtimes(weights["head.weight"], elu(z)) + weights["head.bias"])


def cost_from_output(architecture: Architecture, output: Symbolic, target: Symbolic) -> Symbolic:
    """mean_d (f_d - e_d)^2 (kind "vad"; a stacked ensemble's members combined as its architecture
    says) or mean(o^2) (kind "cost"; ``target`` unused)."""
    if architecture.kind == "cost":
        return ca.sumsqr(output) / output.shape[0]
    if architecture.members == 1:
        return ca.sumsqr(output - target) / 3.0
    members = [output[3 * k : 3 * k + 3] for k in range(architecture.members)]
    if architecture.combine == "mean":
        return ca.sumsqr(sum(members[1:], members[0]) / architecture.members - target) / 3.0
    return sum(ca.sumsqr(member - target) for member in members) / (3.0 * architecture.members)


def casadi_style_function(architecture: Architecture, steps: int, symbolic: Any = ca.SX) -> ca.Function:
    """``style_cost(features (steps, F), weights (n,), target (3,)) -> scalar`` as a CasADi Function.

    ``weights`` is ``flatten_weights``'s vector. For kind "cost" the target is accepted and ignored.
    """
    features = symbolic.sym("features", steps, architecture.feature_dim)
    flat = symbolic.sym("weights", weight_count(architecture))
    target = symbolic.sym("target", 3)
    cost = style_cost_expression(architecture, features, flat, target)
    return ca.Function(
        "style_cost", [features, flat, target], [cost], ["features", "weights", "target"], ["cost"]
    )


def casadi_output_function(architecture: Architecture, steps: int, symbolic: Any = ca.SX) -> ca.Function:
    """``output(features (steps, F), weights (n,)) -> (3,) or (H2,)``: the network's forward pass."""
    features = symbolic.sym("features", steps, architecture.feature_dim)
    flat = symbolic.sym("weights", weight_count(architecture))
    w = unflatten_weights(architecture, flat)
    output = output_from_pool(architecture, pool(waypoint_hidden(architecture, features, w)), w)
    return ca.Function("style_output", [features, flat], [output], ["features", "weights"], ["output"])


def style_cost_expression(
    architecture: Architecture, features: Symbolic, flat_weights: Symbolic, target: Symbolic
) -> Symbolic:
    """The style cost as an expression of features (N, F), flat weights and target (3,)."""
    w = unflatten_weights(architecture, flat_weights)
    output = output_from_pool(architecture, pool(waypoint_hidden(architecture, features, w)), w)
    return cost_from_output(architecture, output, target)
