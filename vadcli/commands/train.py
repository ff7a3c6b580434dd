"""``vad train``: fit the style model to every label in the given files (SPEC §2).

Methods: ``ours`` (one network to VAD, MSE + L1), ``sep`` and ``sep-all`` (one cost network per
evaluation emotion, trained on cost labels c = mean_d (l_d - e_d)^2; SEP sees only the queries made
for that emotion, SEP-ALL every query). Full batch Adam; an iteration cap and a convergence test, never
a wall-clock cap, so results do not depend on the machine's load.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError, PreconditionError
from vadcli.model.records import METHODS, default_architecture
from vadcli.model.style_net import StyleNet, pad_features
from vadcli.registry import load_robot
from vadcli.seeding import child_seed
from vadcli.session.model import ModelRecord, Session, merge_sessions


@dataclass(frozen=True)
class TrainOptions:
    method: str = "ours"
    iterations: int = 3000
    learning_rate: float = 1e-2
    l1: float = 2e-4
    seed: int = 0
    check_every: int = 100
    tolerance: float = 1e-4
    """Stop when the loss fell by less than this fraction over ``check_every`` iterations."""
    evaluation_emotions: int = 6

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InvalidOptionError(f"--method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.iterations <= 0:
            raise InvalidOptionError(f"--iterations must be positive, got {self.iterations}")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise InvalidOptionError(f"--learning-rate must be positive, got {self.learning_rate}")
        if self.l1 < 0:
            raise InvalidOptionError(f"--l1 must be non-negative, got {self.l1}")


@dataclass(frozen=True)
class FitResult:
    weights: dict[str, np.ndarray]
    iterations: int
    final_loss: float
    data_loss: float
    seconds: float


def fit_network(
    net: StyleNet,
    features: list[np.ndarray],
    targets: np.ndarray,
    options: TrainOptions,
    *,
    progress: object | None = None,
) -> FitResult:
    """Full-batch Adam on MSE (kind "vad": targets (N, 3)) or cost regression (kind "cost": (N,)).
    ``progress`` (a ``ProgressTask``) advances by one per iteration run; the caller settles the bar
    when training converges before the cap."""
    batch, mask = pad_features(features)
    y = torch.as_tensor(targets, dtype=torch.float64)
    optimiser = torch.optim.Adam(net.parameters(), lr=options.learning_rate)
    start = time.perf_counter()
    last_check = math.inf
    loss_value = math.inf
    data_value = math.inf
    iteration = 0
    for iteration in range(1, options.iterations + 1):
        out = net(batch, mask)
        data = ((out - y) ** 2).mean() if net.head is not None else (((out**2).mean(-1) - y) ** 2).mean()
        loss = data + options.l1 * net.l1_penalty()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        loss_value, data_value = float(loss.detach()), float(data.detach())
        if progress is not None:
            progress.advance()  # type: ignore[attr-defined]
        if iteration % options.check_every == 0:
            if loss_value > last_check * (1.0 - options.tolerance):
                break
            last_check = loss_value
    return FitResult(net.weights(), iteration, loss_value, data_value, time.perf_counter() - start)


def run(sessions: Sequence[Session], options: TrainOptions, *, report: Reporter = NULL_REPORTER) -> Session:
    merged = merge_sessions(sessions)
    pairs = merged.labelled()
    if not pairs:
        raise PreconditionError("the input files hold no labels; run `vad label` first")
    robot = load_robot(merged.robot)
    features = [item.features for item, _ in pairs]
    labels = np.array([label.vad.as_array() for _, label in pairs])
    networks: dict[str, dict[str, np.ndarray]] = {}
    summary: dict[str, object] = {"labels": len(pairs), "method": options.method}
    kind = "vad" if options.method == "ours" else "cost"
    architecture = default_architecture(robot, kind)
    jobs: list[tuple[str, list[np.ndarray], np.ndarray]] = []
    if options.method == "ours":
        jobs.append(("vad", features, labels))
    else:
        from lexicon import evaluation_emotions

        for name, emotion in evaluation_emotions(options.evaluation_emotions).items():
            e = emotion.as_array()
            chosen = [
                i
                for i, (item, _) in enumerate(pairs)
                if options.method == "sep-all" or item.target_name == name
            ]
            if not chosen:
                report.warn(f"{options.method}: no query was made for {name}; its network stays untrained")
            costs = ((labels[chosen] - e) ** 2).mean(-1) if chosen else np.zeros(0)
            jobs.append((name, [features[i] for i in chosen], costs))
    per_network: dict[str, dict[str, float | int]] = {}
    # The bar counts iterations run against the cap; when a network converges before the cap (or has
    # no data), the iterations it will not run leave the total, so the bar ends full and the ETA is an
    # upper bound over the networks still to train, never a run to a cap training does not reach.
    cap = options.iterations
    total_iterations = cap * len(jobs)
    done = 0
    description = f"training ({options.method}, {len(pairs)} labels; at most {cap} iterations per network)"
    with report.progress(description, total=total_iterations) as bar:
        for index, (name, data_features, data_targets) in enumerate(jobs):
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(child_seed(options.seed, "network-init", index))
                net = StyleNet(architecture)
            if len(data_features) == 0:
                networks[name] = net.weights()
                per_network[name] = {"labels": 0, "iterations": 0}
                total_iterations -= cap
                bar.update(done if total_iterations else 1, total=max(total_iterations, 1))
                continue
            result = fit_network(net, data_features, data_targets, options, progress=bar)
            done += result.iterations
            if result.iterations < cap:
                total_iterations -= cap - result.iterations
                bar.update(done, total=max(total_iterations, 1))
                report.info(
                    f"{name} network: converged at iteration {result.iterations} (cap {cap}), "
                    f"loss {result.final_loss:.4g}"
                )
            else:
                report.info(
                    f"{name} network: stopped at the cap of {cap} iterations, loss {result.final_loss:.4g}"
                )
            networks[name] = result.weights
            per_network[name] = {
                "labels": len(data_features),
                "iterations": result.iterations,
                "final_loss": result.final_loss,
                "data_loss": result.data_loss,
                "seconds": result.seconds,
            }
    uids = sorted({item.uid for item, _ in pairs})
    summary.update(
        {
            "networks": per_network,
            "trained_on_sha256": hashlib.sha256(",".join(uids).encode()).hexdigest(),
            "trajectories": len(uids),
            "options": asdict(options),
        }
    )
    model = ModelRecord(
        method=options.method,
        robot=merged.robot,
        architecture=architecture.as_dict(),
        networks=networks,
        training=summary,
    )
    session = Session(robot=merged.robot, robot_spec=merged.robot_spec)
    return session.with_model(model).with_history("train", options=asdict(options), seed=options.seed)
