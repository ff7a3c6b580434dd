"""Between stored models (ModelRecord) and what optimisers need (StyleTerm).

Nothing here imports torch: an untrained network is drawn by ``vadcli.torch_random`` (bit for bit
PyTorch's default init) and predictions use the numpy forward pass of ``vadcli.model.network``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robots.base import Robot
from vadcli.errors import InvalidInputError, PreconditionError
from vadcli.model.network import (
    PLAN_WITH,
    Architecture,
    StyleTerm,
    check_weights,
    forward,
    pad_arrays,
    stack_members,
)
from vadcli.seeding import child_seed
from vadcli.session.model import ModelRecord
from vadcli.types import VAD

METHODS = ("ours", "sep", "sep-all")
ENSEMBLE_PREFIX = "vad"
"""An ours model's networks: ``vad`` (member 0, the one that plans), then ``vad.1``, ``vad.2``, ..."""


def member_name(index: int) -> str:
    return ENSEMBLE_PREFIX if index == 0 else f"{ENSEMBLE_PREFIX}.{index}"


def ensemble_members(model: ModelRecord) -> list[dict[str, np.ndarray]]:
    """An ours model's networks in member order (one for a model without an ensemble)."""
    if model.method != "ours":
        raise PreconditionError(f"a {model.method} model has no VAD ensemble")
    if ENSEMBLE_PREFIX not in model.networks:
        raise PreconditionError("the model has no 'vad' network")
    members = [dict(model.networks[ENSEMBLE_PREFIX])]
    while member_name(len(members)) in model.networks:
        members.append(dict(model.networks[member_name(len(members))]))
    return members


def ensemble_size(model: ModelRecord) -> int:
    """K, the members of an ours model (1 without an ensemble; 0 for SEP / SEP-ALL)."""
    return len(ensemble_members(model)) if model.method == "ours" else 0


def default_architecture(robot: Robot, kind: str = "vad") -> Architecture:
    waypoint_hidden, trajectory_hidden = robot.spec.network_hidden
    return Architecture(
        feature_dim=len(robot.spec.feature_names),
        waypoint_hidden=waypoint_hidden,
        trajectory_hidden=trajectory_hidden,
        kind=kind,  # type: ignore[arg-type]
    )


def untrained_model(robot: Robot, seed: int) -> ModelRecord:
    """A randomly initialised network (PyTorch's default init, seeded): f_theta before any label."""
    architecture = default_architecture(robot)
    generator_seed = child_seed(seed, "untrained-network")
    return ModelRecord(
        method="ours",
        robot=robot.spec.name,
        architecture=architecture.as_dict(),
        networks={"vad": initial_weights(architecture, generator_seed)},
        training={"labels": 0, "init_seed": generator_seed, "note": "untrained"},
    )


def initial_weights(architecture: Architecture, seed: int) -> dict[str, np.ndarray]:
    """The weights of ``torch.manual_seed(seed); StyleNet(architecture)``, bit for bit, drawn without
    torch (``vadcli.torch_random``): each layer's ``nn.Linear`` init, weight then bias, in order."""
    from vadcli.torch_random import TorchGenerator, linear_init

    generator = TorchGenerator(seed)
    layers = [
        ("waypoint", architecture.feature_dim, architecture.waypoint_hidden),
        ("hidden", 2 * architecture.waypoint_hidden, architecture.trajectory_hidden),
    ]
    if architecture.kind == "vad":
        layers.append(("head", architecture.trajectory_hidden, 3))
    weights: dict[str, np.ndarray] = {}
    for name, inputs, outputs in layers:
        weights[f"{name}.weight"], weights[f"{name}.bias"] = linear_init(generator, inputs, outputs)
    return weights


def style_term(
    model: ModelRecord, target: VAD, alpha: float, emotion: str = "", plan_with: str = "first"
) -> StyleTerm:
    """The style cost for one trajectory (``style_terms`` for one target)."""
    return style_terms(model, [(target, emotion)], alpha, plan_with)[0]


def style_terms(
    model: ModelRecord, targets: Sequence[tuple[VAD, str]], alpha: float, plan_with: str = "first"
) -> list[StyleTerm]:
    """The style cost of each (target VAD, emotion name): ours uses the target VAD, with the one
    network the model plans with, made once for all of them (with an ensemble, as ``plan_with``
    says: ``PLAN_WITH``); SEP uses the named emotion's net."""
    architecture = Architecture.from_dict(dict(model.architecture))
    if plan_with not in PLAN_WITH:
        raise InvalidInputError(f"plan with one of {', '.join(PLAN_WITH)}, not {plan_with!r}")
    if model.method == "ours":
        weights = dict(model.networks["vad"])
        members = ensemble_members(model) if plan_with != "first" else []
        if len(members) > 1:
            architecture, weights = stack_members(architecture, members, plan_with)  # type: ignore[arg-type]
        return [StyleTerm(architecture, weights, target.as_array(), alpha) for target, _ in targets]
    return [_emotion_term(model, architecture, emotion, alpha) for _, emotion in targets]


def _emotion_term(model: ModelRecord, architecture: Architecture, emotion: str, alpha: float) -> StyleTerm:
    """A SEP / SEP-ALL model's style cost: the named emotion's cost network."""
    if not emotion:
        raise InvalidInputError(
            f"a {model.method} model only knows its emotions ({', '.join(sorted(model.networks))}); "
            "ask for one of them by name with --emotion"
        )
    if emotion not in model.networks:
        raise InvalidInputError(
            f"a {model.method} model has no network for {emotion!r}; "
            f"it knows {', '.join(sorted(model.networks))}"
        )
    return StyleTerm(architecture, dict(model.networks[emotion]), None, alpha)


def predict(model: ModelRecord, features: list[np.ndarray]) -> np.ndarray:
    """The model's VAD prediction (B, 3) for trajectories' features (ours only)."""
    if model.method != "ours":
        raise PreconditionError(f"a {model.method} model predicts costs, not VAD")
    architecture = Architecture.from_dict(dict(model.architecture))
    weights = dict(model.networks["vad"])
    check_weights(architecture, weights)
    batch, mask = pad_arrays(features)
    return forward(architecture, weights, batch, mask)


def member_predictions(model: ModelRecord, features: list[np.ndarray]) -> np.ndarray:
    """Every ensemble member's VAD (K, B, 3) for trajectories' features (ours only)."""
    architecture = Architecture.from_dict(dict(model.architecture))
    members = ensemble_members(model)
    for index, weights in enumerate(members):
        check_weights(architecture, weights, member_name(index))
    batch, mask = pad_arrays(features)
    return np.stack([forward(architecture, weights, batch, mask) for weights in members])


def predict_with_spread(model: ModelRecord, features: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The ensemble's mean VAD (B, 3) and its spread, the members' standard deviation (B, 3) with
    K - 1 in the denominator; zeros for a single network (K = 1: no spread to report)."""
    members = member_predictions(model, features)
    if len(members) == 1:
        return members[0], np.zeros_like(members[0])
    return members.mean(0), members.std(0, ddof=1)
