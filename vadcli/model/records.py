"""Between stored models (ModelRecord) and what optimisers need (StyleTerm)."""

from __future__ import annotations

import numpy as np
import torch

from robots.base import Robot
from vadcli.errors import InvalidInputError, PreconditionError
from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
from vadcli.seeding import child_seed
from vadcli.session.model import ModelRecord
from vadcli.types import VAD

METHODS = ("ours", "sep", "sep-all")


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
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(generator_seed)
        net = StyleNet(architecture)
    return ModelRecord(
        method="ours",
        robot=robot.spec.name,
        architecture=architecture.as_dict(),
        networks={"vad": net.weights()},
        training={"labels": 0, "init_seed": generator_seed, "note": "untrained"},
    )


def style_term(model: ModelRecord, target: VAD, alpha: float, emotion: str = "") -> StyleTerm:
    """The style cost for one trajectory: ours uses the target VAD; SEP uses the named emotion's net."""
    architecture = Architecture.from_dict(dict(model.architecture))
    if model.method == "ours":
        return StyleTerm(architecture, dict(model.networks["vad"]), target.as_array(), alpha)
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
    from vadcli.model.style_net import pad_features

    net = StyleNet.from_weights(Architecture.from_dict(dict(model.architecture)), dict(model.networks["vad"]))
    batch, mask = pad_features(features)
    with torch.no_grad():
        return net(batch, mask).numpy()
