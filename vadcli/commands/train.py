"""``vad train``: fit the style model to every label in the given files (SPEC §2).

Methods: ``ours`` (one network to VAD, MSE + L1), ``sep`` and ``sep-all`` (one cost network per
evaluation emotion, trained on cost labels c = mean_d (l_d - e_d)^2; SEP sees only the queries made
for that emotion, SEP-ALL every query). Full batch Adam; an iteration cap and a convergence test, never
a wall-clock cap, so results do not depend on the machine's load.

Two back ends train (``backend``): ``"compiled"``, the C kernel of ``vadcli.model.native_train``
(the default wherever it was built; this module and batched.py then import no torch), and ``"torch"``
(autograd and Adam in torch, the reference). They compute the same losses, gradients (to 1e-15),
convergence rule, caps and Adam steps, summed in another order. Full-batch Adam at a rate of 1e-2 is
chaotic once the loss oscillates (two torch runs that differ only in summation order drift apart as
fast), so on realistic data the back ends' networks can stop at another check, with another final loss
of similar size: the models are equally good, not equal. The compiled back end trains a network
alone or batched with the same arithmetic, bit for bit.

``ensemble`` K > 1 (ours) trains K members from K seeded initialisations, member 0 on every label and
the others on bootstrap resamples (``bootstrap``, drawn from ``stream(seed, "bootstrap", k)``); they are
stored as networks ``vad`` (the one that plans), ``vad.1`` ... ``vad.K-1`` and give the spread of
``vadcli.model.records.predict_with_spread``. SEP / SEP-ALL's networks and an ensemble's members train
as one batched problem (``vadcli.model.batched``; ``batched=False`` trains them one after another).
With the torch back end, ``ours`` with K = 1 and no prior trains exactly as it always did (the same
weights, bit for bit). Initial weights are torch's ``nn.Linear`` initialisation under
``torch.manual_seed``, reproduced in numpy (``seeded_weights``, held equal to torch by a test).

A ``prior`` (a model trained on other people's labels) starts every member from the prior's weights
instead of a seeded initialisation; ``adapt`` says how: ``finetune`` trains all weights with a pull
``prior_weight * sum (theta - theta_prior)^2`` towards the prior, ``head`` keeps the prior's trunk
(per-waypoint and trajectory layers) and trains only the output layer.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError, PreconditionError
from vadcli.model import native_train
from vadcli.model.network import Architecture
from vadcli.model.records import METHODS, default_architecture, ensemble_members, member_name
from vadcli.model.records import initial_weights as seeded_weights  # torch's init under manual_seed
from vadcli.registry import load_robot
from vadcli.seeding import child_seed, stream
from vadcli.session.model import ModelRecord, Session, merge_sessions

if TYPE_CHECKING:
    from robots.base import FeatureTransform
    from vadcli.model.batched import FitSettings
    from vadcli.model.style_net import StyleNet

MAX_ENSEMBLE = 32
"""The most members of an ensemble (a session file holds at most 64 networks)."""
ADAPT_MODES = ("finetune", "head")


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
    ensemble: int = 1
    """K members (ours only); K = 1 is the single network."""
    bootstrap: bool = True
    """Ensembles: members 1..K-1 train on bootstrap resamples of the labels (member 0, the one that
    plans, on all of them), which gives the spread its size; False: all on every label."""
    batched: bool = True
    """SEP / SEP-ALL networks and ensemble members as one batched problem (False: one at a time)."""
    adapt: str = "finetune"
    """With a prior: ``finetune`` (all weights, pulled towards the prior) or ``head`` (output layer only)."""
    prior_weight: float = 0.1
    """With a prior and ``adapt="finetune"``: weight of sum (theta - theta_prior)^2. 0.1 and finetune
    gave the lowest held-out error of the settings tried with 10 personal labels (docs/results.md)."""
    augment: tuple[str, ...] = ()
    """Symmetries of the robot's world (``robots.base.Symmetric``) whose transforms of every labelled
    trajectory are added to the training set with its label; () trains on the labels alone."""
    backend: str = native_train.DEFAULT_BACKEND
    """``"compiled"`` (the C trainer, the default where it was built) or ``"torch"`` (the reference)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InvalidOptionError(f"--method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.iterations <= 0:
            raise InvalidOptionError(f"--iterations must be positive, got {self.iterations}")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise InvalidOptionError(f"--learning-rate must be positive, got {self.learning_rate}")
        if self.l1 < 0:
            raise InvalidOptionError(f"--l1 must be non-negative, got {self.l1}")
        if not 1 <= self.ensemble <= MAX_ENSEMBLE:
            raise InvalidOptionError(f"--ensemble must be between 1 and {MAX_ENSEMBLE}, got {self.ensemble}")
        if self.ensemble > 1 and self.method != "ours":
            raise InvalidOptionError(f"--ensemble applies to method ours, not {self.method}")
        if self.adapt not in ADAPT_MODES:
            raise InvalidOptionError(f"--adapt must be one of {', '.join(ADAPT_MODES)}, got {self.adapt!r}")
        if not (self.prior_weight >= 0 and math.isfinite(self.prior_weight)):
            raise InvalidOptionError(f"--prior-weight must be non-negative, got {self.prior_weight}")
        check_distinct(self.augment)
        if self.backend not in native_train.BACKENDS:
            choices = ", ".join(native_train.BACKENDS)
            raise InvalidOptionError(f"the training back end must be one of {choices}, got {self.backend!r}")
        if self.backend == "compiled" and not native_train.available():
            raise InvalidOptionError(
                "the compiled trainer was not built (vadcli/model/_train.c, needs a C compiler at install); "
                "train with the torch back end"
            )

    def fit_settings(self, anchor: float = 0.0, trainable: tuple[str, ...] | None = None) -> FitSettings:
        """The batched trainer's settings of these options (``anchor``: the pull towards a prior's
        weights; ``trainable``: the parameters trained, None for all)."""
        from vadcli.model.batched import FitSettings

        return FitSettings(
            iterations=self.iterations,
            learning_rate=self.learning_rate,
            l1=self.l1,
            check_every=self.check_every,
            tolerance=self.tolerance,
            anchor=anchor,
            trainable=trainable,
            backend=self.backend,
        )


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
    """Full-batch Adam in torch on MSE (kind "vad": targets (N, 3)) or cost regression (kind "cost":
    (N,)). ``progress`` (a ``ProgressTask``) advances by one per iteration run; the caller settles the
    bar when training converges before the cap."""
    import torch

    from vadcli.model.style_net import pad_features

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


Job = tuple[str, list[int], np.ndarray]
"""A network to train: its name, the indices of the labelled pairs it trains on (an index drawn twice
by a bootstrap resample appears twice), and its targets, one per index."""


def run(
    sessions: Sequence[Session],
    options: TrainOptions,
    *,
    report: Reporter = NULL_REPORTER,
    prior: ModelRecord | None = None,
) -> Session:
    merged = merge_sessions(sessions)
    pairs = merged.labelled()
    if not pairs:
        raise PreconditionError("the input files hold no labels; run `vad label` first")
    robot = load_robot(merged.robot)
    features = [item.features for item, _ in pairs]
    labels = np.array([label.vad.as_array() for _, label in pairs])
    summary: dict[str, object] = {"labels": len(pairs), "method": options.method}
    kind = "vad" if options.method == "ours" else "cost"
    architecture = default_architecture(robot, kind)
    if prior is not None:
        check_prior(prior, options, merged.robot, architecture)
    jobs: list[Job] = []
    count = len(pairs)
    if options.method == "ours":
        everything = list(range(len(pairs)))
        jobs.append((member_name(0), everything, labels))
        for k in range(1, options.ensemble):
            chosen = everything
            if options.bootstrap:
                draws = stream(options.seed, "bootstrap", k).integers(0, len(pairs), size=len(pairs))
                chosen = sorted(int(i) for i in draws)
            jobs.append((member_name(k), chosen, labels[chosen]))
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
            jobs.append((name, chosen, costs))
    if options.augment:
        features, jobs = augmented(robot, features, jobs, options.augment, count)
        summary["augment"] = list(options.augment)
        summary["examples"] = len(features)
    initial = initial_weights(architecture, jobs, options, prior)
    single = options.method == "ours" and options.ensemble == 1 and prior is None
    if prior is None and (single or not options.batched):  # adapting a prior needs fit_stacked's pull
        networks, per_network = _train_one_by_one(architecture, jobs, initial, features, options, report)
    else:
        networks, per_network = _train_batched(architecture, jobs, initial, features, options, report, prior)
    if options.augment:  # each network's labels, not its copies of them
        copies = len(features) // count
        for record in per_network.values():
            record["labels"] = int(record["labels"]) // copies
    uids = sorted({item.uid for item, _ in pairs})
    summary.update(
        {
            "networks": per_network,
            "trained_on_sha256": hashlib.sha256(",".join(uids).encode()).hexdigest(),
            "trajectories": len(uids),
            "options": asdict(options),
        }
    )
    if options.ensemble > 1:
        summary["ensemble"] = options.ensemble
    if prior is not None:
        summary["prior"] = {
            "sha256": prior.sha256,
            "labels": prior.training.get("labels"),
            "adapt": options.adapt,
            "prior_weight": options.prior_weight if options.adapt == "finetune" else 0.0,
        }
    model = ModelRecord(
        method=options.method,
        robot=merged.robot,
        architecture=architecture.as_dict(),
        networks=networks,
        training=summary,
    )
    session = Session(robot=merged.robot, robot_spec=merged.robot_spec)
    return session.with_model(model).with_history("train", options=asdict(options), seed=options.seed)


def _labels_text(features: Sequence[np.ndarray], options: TrainOptions) -> str:
    """What a training fits, for its progress bar: "20 labels", or "120 motions: the labelled ones and
    their mirror, shift copies"."""
    if not options.augment:
        return f"{len(features)} labels"
    return f"{len(features)} motions: the labelled ones and their {', '.join(options.augment)} copies"


def symmetries(robot: object, names: Sequence[str], option: str = "--augment") -> dict[str, FeatureTransform]:
    """The robot's feature symmetries (``robots.base.Symmetric``), after checking that it has every one of
    ``names``, each once (an InvalidOptionError naming ``option`` otherwise)."""
    from robots.base import Symmetric

    available = robot.feature_symmetries if isinstance(robot, Symmetric) else {}
    for name in names:
        if name not in available:
            offered = ", ".join(sorted(available)) or "none"
            raise InvalidOptionError(
                f"{option}: {name!r} is not a symmetry of this robot (it has: {offered})"
            )
    check_distinct(names, option)
    return available


def check_distinct(names: Sequence[str], option: str = "--augment") -> None:
    """An InvalidOptionError naming ``option`` where ``names`` holds a symmetry twice."""
    if len(set(names)) != len(names):
        raise InvalidOptionError(f"{option} names a symmetry twice: {', '.join(names)}")


def augmented(
    robot: object, features: list[np.ndarray], jobs: list[Job], names: Sequence[str], count: int
) -> tuple[list[np.ndarray], list[Job]]:
    """The training set grown by the robot's symmetries ``names``, applied in turn to every copy made so
    far (so ``mirror`` then ``shift`` also shifts the mirrored motions). Copy j of trajectory i is at
    index j * count + i; every job's chosen trajectories and targets are repeated for each copy."""
    available = symmetries(robot, names)
    copies = [list(features[:count])]
    for name in names:
        transform = available[name]
        grown: list[list[np.ndarray]] = []
        for copy in copies:
            made = [transform(f) for f in copy]  # each a list of the same number of transforms
            grown.extend([m[k] for m in made] for k in range(len(made[0])))
        copies.extend(grown)
    out = [f for copy in copies for f in copy]
    repeated: list[Job] = []
    for name, chosen, targets in jobs:
        indices = [j * count + i for j in range(len(copies)) for i in chosen]
        repeated.append((name, indices, np.concatenate([targets] * len(copies)) if len(chosen) else targets))
    return out, repeated


def population_prior(
    files: Sequence[tuple[str, Session]], options: TrainOptions, *, report: Reporter = NULL_REPORTER
) -> ModelRecord:
    """The prior ``--prior`` names: the model of one model file, or a model trained (with ``options``,
    no prior) on the pooled labels of label files."""
    with_model = [(path, s) for path, s in files if s.model is not None]
    if with_model:
        if len(files) != 1:
            raise InvalidInputError(
                f"--prior takes one model file or any number of label files; {with_model[0][0]} holds "
                f"a model and {len(files) - 1} more file(s) were given"
            )
        model = with_model[0][1].model
        assert model is not None
        return model
    for path, s in files:
        if not s.labels:
            raise PreconditionError(f"{path}: --prior file holds neither a model nor labels")
    report.info(f"training the population prior on the labels of {len(files)} file(s)")
    session = run([s for _, s in files], options, report=report)
    assert session.model is not None
    return session.model


def check_prior(prior: ModelRecord, options: TrainOptions, robot: str, architecture: Architecture) -> None:
    """A prior must be an ours model of the same robot and network sizes."""
    if prior.method != "ours" or options.method != "ours":
        raise InvalidInputError(
            f"a prior adapts ours models: the prior is a {prior.method} model, --method is {options.method}"
        )
    if prior.robot != robot:
        raise InvalidInputError(
            f"the prior is a model for robot {prior.robot!r}, the labels are for {robot!r}"
        )
    theirs = Architecture.from_dict(dict(prior.architecture))
    if theirs != architecture:
        raise InvalidInputError(
            f"the prior's network {theirs.as_dict()} differs from this robot's {architecture.as_dict()}"
        )


def initial_weights(
    architecture: Architecture, jobs: Sequence[Job], options: TrainOptions, prior: ModelRecord | None
) -> list[dict[str, np.ndarray]]:
    """Each job's starting weights: a seeded initialisation (``child_seed(seed, "network-init", i)``),
    or with a prior its member i mod K_prior."""
    if prior is not None:
        members = ensemble_members(prior)
        return [{k: v.copy() for k, v in members[i % len(members)].items()} for i in range(len(jobs))]
    return [
        seeded_weights(architecture, child_seed(options.seed, "network-init", index))
        for index in range(len(jobs))
    ]


def _train_one_by_one(
    architecture: Architecture,
    jobs: Sequence[Job],
    initial: Sequence[dict[str, np.ndarray]],
    features: list[np.ndarray],
    options: TrainOptions,
    report: Reporter,
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, float | int]]]:
    networks: dict[str, dict[str, np.ndarray]] = {}
    per_network: dict[str, dict[str, float | int]] = {}
    # The bar counts iterations run against the cap; when a network converges before the cap (or has
    # no data), the iterations it will not run leave the total, so the bar ends full and the ETA is an
    # upper bound over the networks still to train, never a run to a cap training does not reach.
    cap = options.iterations
    total_iterations = cap * len(jobs)
    done = 0
    fitted = _labels_text(features, options)
    description = f"training ({options.method}, {fitted}; at most {cap} iterations per network)"
    with report.progress(description, total=total_iterations) as bar:
        for (name, chosen, data_targets), weights in zip(jobs, initial, strict=True):
            if len(chosen) == 0:
                networks[name] = {k: np.array(v, dtype=np.float64) for k, v in weights.items()}
                per_network[name] = {"labels": 0, "iterations": 0}
                total_iterations -= cap
                bar.update(done if total_iterations else 1, total=max(total_iterations, 1))
                continue
            if options.backend == "compiled":
                result = _fit_compiled(architecture, weights, features, chosen, data_targets, options, bar)
            else:
                result = _fit_torch(
                    architecture, weights, [features[i] for i in chosen], data_targets, options, bar
                )
            done += result.iterations
            if result.iterations < cap:
                total_iterations -= cap - result.iterations
                bar.update(done, total=max(total_iterations, 1))
            networks[name] = result.weights
            per_network[name] = _network_summary(
                report,
                name,
                labels=len(chosen),
                iterations=result.iterations,
                cap=cap,
                converged=result.iterations < cap,
                final_loss=result.final_loss,
                data_loss=result.data_loss,
                seconds=result.seconds,
            )
    return networks, per_network


def _fit_torch(
    architecture: Architecture,
    weights: dict[str, np.ndarray],
    features: list[np.ndarray],
    targets: np.ndarray,
    options: TrainOptions,
    progress: object,
) -> FitResult:
    import torch

    from vadcli.model.style_net import StyleNet

    with torch.random.fork_rng(devices=[]):  # building a net draws an init: keep the global stream
        net = StyleNet.from_weights(architecture, weights)
    return fit_network(net, features, targets, options, progress=progress)


def _fit_compiled(
    architecture: Architecture,
    weights: dict[str, np.ndarray],
    features: list[np.ndarray],
    chosen: list[int],
    targets: np.ndarray,
    options: TrainOptions,
    progress: object,
) -> FitResult:
    """One network in the compiled trainer, as one member of a batched problem (the same arithmetic
    as when it trains batched with others): every label in the batch, weighted by how often
    ``chosen`` names it."""
    from vadcli.model.batched import fit_stacked

    sample_weights = np.zeros((1, len(features)))
    np.add.at(sample_weights[0], chosen, 1.0)
    stacked_targets = np.zeros((1, len(features), *targets.shape[1:]))
    stacked_targets[0, chosen] = targets
    fits, seconds = fit_stacked(
        architecture,
        [weights],
        features,
        stacked_targets,
        sample_weights,
        options.fit_settings(),
        progress=progress,
    )
    fit = fits[0]
    return FitResult(fit.weights, fit.iterations, fit.final_loss, fit.data_loss, seconds)


def _network_summary(
    report: Reporter,
    name: str,
    *,
    labels: int,
    iterations: int,
    cap: int,
    converged: bool,
    final_loss: float,
    data_loss: float,
    seconds: float,
) -> dict[str, float | int]:
    """Say how one network's training ended, and its entry in the model's training record."""
    if converged:
        report.info(f"{name} network: converged at iteration {iterations} (cap {cap}), loss {final_loss:.4g}")
    else:
        report.info(f"{name} network: stopped at the cap of {cap} iterations, loss {final_loss:.4g}")
    return {
        "labels": labels,
        "iterations": iterations,
        "final_loss": final_loss,
        "data_loss": data_loss,
        "seconds": seconds,
    }


def _train_batched(
    architecture: Architecture,
    jobs: Sequence[Job],
    initial: Sequence[dict[str, np.ndarray]],
    features: list[np.ndarray],
    options: TrainOptions,
    report: Reporter,
    prior: ModelRecord | None,
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, float | int]]]:
    from vadcli.model.batched import TRUNK, fit_stacked

    networks: dict[str, dict[str, np.ndarray]] = {}
    per_network: dict[str, dict[str, float | int]] = {}
    trained = [index for index, (_, chosen, _) in enumerate(jobs) if chosen]
    for index, (name, chosen, _) in enumerate(jobs):
        if not chosen:
            networks[name] = dict(initial[index])
            per_network[name] = {"labels": 0, "iterations": 0}
    if not trained:
        return networks, per_network
    count = len(features)
    shape = (len(trained), count, 3) if architecture.kind == "vad" else (len(trained), count)
    targets = np.zeros(shape)
    weights = np.zeros((len(trained), count))
    for row, index in enumerate(trained):
        _, chosen, data_targets = jobs[index]
        targets[row, chosen] = data_targets
        np.add.at(weights[row], chosen, 1.0)  # a bootstrap sample counts a label as often as drawn
    trainable = None
    anchor = 0.0
    if prior is not None:
        if options.adapt == "head":
            trainable = tuple(n for n in architecture.parameter_shapes() if n not in TRUNK)
        else:
            anchor = options.prior_weight
    settings = options.fit_settings(anchor, trainable)
    cap = options.iterations
    description = (
        f"training ({options.method}, {_labels_text(features, options)}; {len(trained)} networks batched, "
        f"at most {cap} iterations)"
    )
    with report.progress(description, total=cap) as bar:
        fits, seconds = fit_stacked(
            architecture,
            [initial[i] for i in trained],
            features,
            targets,
            weights,
            settings,
            anchor=[initial[i] for i in trained] if anchor > 0 else None,
            progress=bar,
        )
        bar.update(cap, total=cap)
    for index, fit in zip(trained, fits, strict=True):
        name, chosen, _ = jobs[index]
        networks[name] = fit.weights
        per_network[name] = _network_summary(
            report,
            name,
            labels=len(chosen),
            iterations=fit.iterations,
            cap=cap,
            converged=fit.converged,
            final_loss=fit.final_loss,
            data_loss=fit.data_loss,
            seconds=seconds / len(trained),
        )
    ordered = {name: networks[name] for name, _, _ in jobs}
    return ordered, {name: per_network[name] for name, _, _ in jobs}
