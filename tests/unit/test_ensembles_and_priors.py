"""Ensembles, batched training, uncertainty-driven query strategies and population priors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers import WarningsReporter, small_session, with_target_names
from vadcli.commands import query, train
from vadcli.commands.train import TrainOptions, fit_network
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.model.batched import FitSettings, fit_stacked, stack, stacked_forward
from vadcli.model.records import ensemble_members, ensemble_size, predict, predict_with_spread
from vadcli.model.style_net import Architecture, StyleNet, pad_features
from vadcli.queries import Uncertainty, coverage_cost, point_weights, select_targets, uncertainty_at
from vadcli.session.io import read_session, write_session

ARCH = Architecture(feature_dim=8, waypoint_hidden=8, trajectory_hidden=16)


def test_stacked_forward_is_each_network_forward() -> None:
    rng = np.random.default_rng(0)
    nets = []
    for seed in range(3):
        torch.manual_seed(seed)
        nets.append(StyleNet(ARCH))
    batch, mask = pad_features([rng.random((n, 8)) for n in (5, 12, 9)])
    stacked = stack(ARCH, [net.weights() for net in nets])
    with torch.no_grad():
        together = stacked_forward(stacked, batch, mask)
        for m, net in enumerate(nets):
            torch.testing.assert_close(together[m], net(batch, mask), rtol=0, atol=1e-13)
        per_member = stacked_forward(stacked, batch.expand(3, -1, -1, -1), mask.expand(3, -1, -1))
    torch.testing.assert_close(per_member, together, rtol=0, atol=1e-13)


def test_one_batched_member_follows_the_single_network_path() -> None:
    session = small_session(3)
    features = [item.features for item, _ in session.labelled()]
    labels = np.array([label.vad.as_array() for _, label in session.labelled()])
    torch.manual_seed(0)
    start = StyleNet(ARCH).weights()
    single = fit_network(StyleNet.from_weights(ARCH, start), features, labels, TrainOptions(iterations=200))
    fits, _ = fit_stacked(
        ARCH, [start], features, labels[None], np.ones((1, 3)), FitSettings(200, 1e-2, 2e-4, 100, 1e-4)
    )
    assert fits[0].iterations == single.iterations == 200
    for name, value in single.weights.items():
        np.testing.assert_allclose(fits[0].weights[name], value, rtol=0, atol=1e-10)
    assert fits[0].data_loss == pytest.approx(single.data_loss, rel=1e-8)


def test_each_member_converges_on_its_own() -> None:
    session = small_session(3)
    features = [item.features for item, _ in session.labelled()]
    labels = np.array([label.vad.as_array() for _, label in session.labelled()])
    starts = []
    for seed in range(3):
        torch.manual_seed(seed)
        starts.append(StyleNet(ARCH).weights())
    targets = np.stack([labels, -labels, labels[::-1]])
    # A strict test (the loss must fall by 10 % every 50 iterations) so that members stop early, at
    # different checks, and the runs stay short enough for batched and single arithmetic to agree.
    settings = FitSettings(600, 1e-2, 2e-4, 50, 0.1)
    together, _ = fit_stacked(ARCH, starts, features, targets, np.ones((3, 3)), settings)
    # Each member stops where it would have stopped alone, with the weights it would have had alone,
    # while the others go on: a converged member is frozen, not dragged along to the longest run.
    iterations = []
    for m in range(3):
        alone, _ = fit_stacked(
            ARCH, starts[m : m + 1], features, targets[m : m + 1], np.ones((1, 3)), settings
        )
        assert together[m].iterations == alone[0].iterations < 600 and together[m].converged
        for name, value in alone[0].weights.items():
            np.testing.assert_allclose(together[m].weights[name], value, rtol=0, atol=1e-9)
        iterations.append(together[m].iterations)
    assert len(set(iterations)) > 1, iterations


def test_ensemble_k1_is_todays_model_and_k5_has_a_spread() -> None:
    session = small_session(3)
    one = train.run([session], TrainOptions(seed=4, iterations=150)).model
    sequential = train.run([session], TrainOptions(seed=4, iterations=150, batched=False)).model
    five = train.run([session], TrainOptions(seed=4, iterations=150, ensemble=5)).model
    assert one is not None and sequential is not None and five is not None
    assert one.sha256 == sequential.sha256 and sorted(one.networks) == ["vad"]
    assert sorted(five.networks) == ["vad", "vad.1", "vad.2", "vad.3", "vad.4"]
    assert ensemble_size(one) == 1 and ensemble_size(five) == 5 and five.training["ensemble"] == 5
    features = [t.features for t in session.trajectories]
    mean, spread = predict_with_spread(five, features)
    members = np.stack(
        [
            predict(type(five)(five.method, five.robot, five.architecture, {"vad": m}), features)
            for m in ensemble_members(five)
        ]
    )
    np.testing.assert_allclose(mean, members.mean(0), atol=1e-12)
    np.testing.assert_allclose(spread, members.std(0, ddof=1), atol=1e-12)
    assert spread.shape == (3, 3) and spread.min() >= 0 and spread.max() > 1e-4
    np.testing.assert_array_equal(predict_with_spread(one, features)[1], np.zeros((3, 3)))
    # Member 0 (the planning network) trains on every label either way; the others on bootstrap
    # resamples unless told not to, and then all of them see the same labels and differ by their start.
    same = train.run([session], TrainOptions(seed=4, iterations=150, ensemble=5, bootstrap=False)).model
    assert same is not None
    for name, value in same.networks["vad"].items():
        np.testing.assert_allclose(five.networks["vad"][name], value, rtol=0, atol=1e-9)
    resampled = [
        k
        for k in range(1, 5)
        if not np.allclose(five.networks[f"vad.{k}"]["head.bias"], same.networks[f"vad.{k}"]["head.bias"])
    ]
    assert resampled, "no member was trained on a resample"
    again = train.run([session], TrainOptions(seed=4, iterations=150, ensemble=5)).model
    assert again is not None and again.sha256 == five.sha256  # the resamples are seeded


def test_ensemble_members_survive_the_session_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    session = train.run([small_session(3)], TrainOptions(seed=1, iterations=200, ensemble=3))
    path = tmp_path / "m.h5"
    write_session(session, str(path))
    back = read_session(str(path)).model
    assert back is not None and session.model is not None
    assert back.sha256 == session.model.sha256 and ensemble_size(back) == 3


def test_batched_sep_trains_each_emotion_on_its_own_queries() -> None:
    session = with_target_names(small_session(3), ["joy", "sadness", "joy"])
    options = {"method": "sep", "evaluation_emotions": 4, "iterations": 300}
    batched = train.run([session], TrainOptions(**options)).model  # type: ignore[arg-type]
    sequential = train.run([session], TrainOptions(**options, batched=False)).model  # type: ignore[arg-type]
    assert batched is not None and sequential is not None
    for name in ("joy", "sadness"):
        b, s = batched.training["networks"][name], sequential.training["networks"][name]
        assert b["labels"] == s["labels"] and b["iterations"] == s["iterations"]
        assert b["data_loss"] == pytest.approx(s["data_loss"], rel=1e-6)
        for parameter, value in sequential.networks[name].items():
            np.testing.assert_allclose(batched.networks[name][parameter], value, atol=1e-9)
    # Emotions no query was made for stay at their (identical) initialisation, with no labels.
    for name in ("fear", "confidence"):
        assert batched.training["networks"][name] == {"labels": 0, "iterations": 0}
        for parameter, value in sequential.networks[name].items():
            np.testing.assert_array_equal(batched.networks[name][parameter], value)


def test_training_options_are_checked() -> None:
    with pytest.raises(InvalidOptionError, match="--ensemble"):
        TrainOptions(ensemble=0)
    with pytest.raises(InvalidOptionError, match="method ours"):
        TrainOptions(method="sep", ensemble=3)
    with pytest.raises(InvalidOptionError, match="--adapt"):
        TrainOptions(adapt="sideways")


def test_a_prior_starts_adaptation_and_head_keeps_the_trunk() -> None:
    population = small_session(3)
    prior = train.run([population], TrainOptions(seed=2, iterations=300)).model
    assert prior is not None
    mine = small_session(2)
    head = train.run([mine], TrainOptions(adapt="head", iterations=200), prior=prior).model
    tuned = train.run([mine], TrainOptions(iterations=200, prior_weight=10.0), prior=prior).model
    free = train.run([mine], TrainOptions(iterations=200, prior_weight=0.0), prior=prior).model
    assert head is not None and tuned is not None and free is not None
    for name in ("waypoint.weight", "waypoint.bias", "hidden.weight", "hidden.bias"):
        np.testing.assert_array_equal(head.networks["vad"][name], prior.networks["vad"][name])
    assert not np.array_equal(head.networks["vad"]["head.weight"], prior.networks["vad"]["head.weight"])

    def distance(model) -> float:  # type: ignore[no-untyped-def]
        return sum(
            float(((model.networks["vad"][k] - v) ** 2).sum()) for k, v in prior.networks["vad"].items()
        )

    assert distance(tuned) < distance(free)  # the pull keeps the adapted model near the prior
    assert tuned.training["prior"]["sha256"] == prior.sha256
    sep = train.run(
        [with_target_names(small_session(2), ["joy", "joy"])], TrainOptions(method="sep", iterations=50)
    ).model
    assert sep is not None
    with pytest.raises(InvalidInputError, match="prior"):
        train.run([mine], TrainOptions(), prior=sep)


def test_uncertainty_tends_to_the_prior_far_from_what_was_seen() -> None:
    seen = Uncertainty(means=np.array([[0.5, 0.5, 0.5]]), variances=np.full((1, 3), 0.01))
    near, far = uncertainty_at(np.array([[0.5, 0.5, 0.5], [-0.9, -0.9, -0.9]]), seen)
    np.testing.assert_allclose(near, (0.01 + 1 / 3) / 2)
    np.testing.assert_allclose(far, 1 / 3, rtol=1e-6)
    points = np.array([[0.5, 0.5, 0.5], [-0.9, -0.9, -0.9]])
    for strategy in ("disagreement", "info-gain"):
        weights = point_weights(strategy, points, seen)
        assert weights.mean() == pytest.approx(1.0) and weights[1] > weights[0]


def test_uncertainty_strategies_cover_where_the_ensemble_is_unsure() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (3000, 3))
    previous = rng.uniform(-1, 1, (6, 3))
    # The ensemble is sure wherever valence is positive and unsure elsewhere.
    grid = rng.uniform(-1, 1, (400, 3))
    variance = np.where(grid[:, :1] > 0, 0.001, 0.3).repeat(3, 1)
    unsure = Uncertainty(means=grid, variances=variance)
    for strategy in ("disagreement", "info-gain"):
        chosen = select_targets(
            strategy,
            12,
            np.random.default_rng(1),
            emotive=points,
            previous_labels=previous,
            uncertainty=unsure,
        )
        active = select_targets(
            "active", 12, np.random.default_rng(1), emotive=points, previous_labels=previous
        )
        valence = np.array([t.vad.valence for t in chosen])
        active_valence = np.array([t.vad.valence for t in active])
        assert (valence < 0).sum() > (active_valence < 0).sum()
        assert valence.mean() < active_valence.mean() - 0.08
        weights = point_weights(strategy, points, unsure)
        every = np.concatenate([previous, [t.vad.as_array() for t in chosen]])
        other = np.concatenate([previous, [t.vad.as_array() for t in active]])
        assert coverage_cost(points, every, weights) < coverage_cost(points, other, weights)
    # Without an ensemble they are the coverage objective itself.
    plain = select_targets(
        "disagreement", 8, np.random.default_rng(1), emotive=points, previous_labels=previous
    )
    active = select_targets("active", 8, np.random.default_rng(1), emotive=points, previous_labels=previous)
    assert [t.vad for t in plain] == [t.vad for t in active]


def test_choose_reads_the_ensemble_and_says_when_it_falls_back() -> None:
    session = small_session(3)
    single = train.run([session], TrainOptions(iterations=100)).model
    ensemble = train.run([session], TrainOptions(iterations=100, ensemble=3)).model
    options = query.QueryOptions(batch=4, strategy="disagreement", seed=3, round=1)
    report = WarningsReporter()
    fallback, _ = query.choose([session], options, single, report=report)  # type: ignore[arg-type]
    assert len(report.messages) == 1 and "no ensemble" in report.messages[0]
    active, _ = query.choose([session], query.QueryOptions(batch=4, strategy="active", seed=3, round=1))
    assert [t.vad for t in fallback] == [t.vad for t in active]
    report = WarningsReporter()
    informed, _ = query.choose([session], options, ensemble, report=report)  # type: ignore[arg-type]
    assert report.messages == [] and [t.vad for t in informed] != [t.vad for t in active]


def test_the_python_api_trains_ensembles_and_adapts_priors() -> None:
    from vadcli import api

    population = api.train(small_session(3), iterations=100, quiet=True)
    assert population.model is not None
    personal = api.train(small_session(2), prior=population, iterations=100, ensemble=2, quiet=True)
    assert personal.model is not None and ensemble_size(personal.model) == 2
    assert personal.model.training["prior"]["sha256"] == population.model.sha256
    assert personal.model.training["prior"]["prior_weight"] == 0.1
