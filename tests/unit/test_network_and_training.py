"""The style network (SPEC §2), query selection (§5) and training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.helpers import small_session, teach, with_target_names
from vadcli.commands import train
from vadcli.errors import InvalidOptionError, PreconditionError
from vadcli.model.records import predict, untrained_model
from vadcli.model.style_net import Architecture, StyleNet, pad_features, weights_hash
from vadcli.queries import coverage_cost, select_targets

ARCH = Architecture(feature_dim=8, waypoint_hidden=8, trajectory_hidden=16)


def test_padding_does_not_change_the_output() -> None:
    torch.manual_seed(0)
    net = StyleNet(ARCH)
    rng = np.random.default_rng(0)
    short, long = rng.random((12, 8)), rng.random((30, 8))
    batch, mask = pad_features([short, long])
    alone, alone_mask = pad_features([short])
    with torch.no_grad():
        together = net(batch, mask)[0]
        single = net(alone, alone_mask)[0]
    torch.testing.assert_close(together, single, rtol=0, atol=1e-12)
    assert mask.sum().item() == 42


def test_pooling_is_the_mean_and_a_stable_logsumexp() -> None:
    torch.manual_seed(1)
    net = StyleNet(ARCH)
    features = torch.full((1, 5, 8), 1e3, dtype=torch.float64)  # large activations
    out = net(features, torch.ones(1, 5, dtype=torch.bool))
    assert torch.isfinite(out).all() and out.abs().max() <= 1.0


def test_weights_round_trip_and_hash() -> None:
    torch.manual_seed(2)
    net = StyleNet(ARCH)
    weights = net.weights()
    again = StyleNet.from_weights(ARCH, weights)
    assert weights_hash(again.weights()) == weights_hash(weights)
    weights["head.bias"] = weights["head.bias"] + 1e-9
    assert weights_hash(weights) != weights_hash(net.weights())
    assert net.l1_penalty().item() == pytest.approx(
        sum(np.abs(weights[k]).sum() for k in ("waypoint.weight", "hidden.weight", "head.weight"))
    )


def test_uniform_and_eval_strategies() -> None:
    rng = np.random.default_rng(0)
    targets = select_targets("uniform", 200, rng)
    values = np.array([t.vad.as_array() for t in targets])
    assert values.min() >= -1 and values.max() <= 1 and abs(values.mean()) < 0.1
    from lexicon import evaluation_emotions

    chosen = select_targets("eval", 50, rng, evaluation=evaluation_emotions(4))
    assert {t.name for t in chosen} <= {"sadness", "joy", "fear", "confidence"}
    assert len({t.name for t in chosen}) == 4
    with pytest.raises(InvalidOptionError):
        select_targets("greedy", 3, rng)


def test_active_targets_cover_what_previous_labels_left_uncovered() -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (2000, 3))
    previous = np.array([[0.8, 0.8, 0.8], [0.7, 0.9, 0.6], [0.9, 0.6, 0.9]])  # one corner covered
    active = np.array(
        [t.vad.as_array() for t in select_targets("active", 6, rng, emotive=points, previous_labels=previous)]
    )
    kmeans = np.array([t.vad.as_array() for t in select_targets("kmeans", 6, rng, emotive=points)])
    # With the labels held fixed, active's new targets avoid the covered corner ...
    assert np.linalg.norm(active - np.array([0.8, 0.8, 0.8]), axis=1).min() > 0.4
    # ... and cover the distribution better than k-means that ignores the labels.
    both = np.concatenate([active, previous])
    assert coverage_cost(points, both) < coverage_cost(points, np.concatenate([kmeans, previous]))
    # Round 1 (no labels) is uniform, as in the paper.
    first = select_targets("active", 5, np.random.default_rng(1), emotive=points)
    assert len(first) == 5


def test_training_needs_labels_and_is_deterministic() -> None:
    with pytest.raises(PreconditionError, match="no labels"):
        train.run([small_session(2, labelled=False)], train.TrainOptions())
    session = small_session(3)
    a = train.run([session], train.TrainOptions(seed=4, iterations=300)).model
    b = train.run([session], train.TrainOptions(seed=4, iterations=300)).model
    c = train.run([session], train.TrainOptions(seed=5, iterations=300)).model
    assert a is not None and b is not None and c is not None
    assert a.sha256 == b.sha256 and a.sha256 != c.sha256
    assert a.training["networks"]["vad"]["data_loss"] < 0.05


def test_sep_and_sep_all_train_one_cost_network_per_emotion() -> None:
    named = with_target_names(small_session(3), ["joy", "sadness", "joy"])
    sep = train.run([named], train.TrainOptions(method="sep", evaluation_emotions=2, iterations=200)).model
    sep_all = train.run(
        [named], train.TrainOptions(method="sep-all", evaluation_emotions=2, iterations=200)
    ).model
    assert sep is not None and sep_all is not None
    assert sorted(sep.networks) == ["joy", "sadness"]
    assert (
        sep.training["networks"]["joy"]["labels"] == 2 and sep.training["networks"]["sadness"]["labels"] == 1
    )
    assert sep_all.training["networks"]["joy"]["labels"] == 3
    assert sep.architecture["kind"] == "cost" and "head.weight" not in sep.networks["joy"]


def test_teaching_beats_the_untrained_model_on_held_out_trajectories() -> None:
    _, trained = teach(
        rounds=2, batch=20, seed=1
    )  # 40 labels: 0.10-0.27 of the untrained error over seeds 1-3
    model = trained.model
    assert model is not None
    held_sessions, _ = teach(rounds=1, batch=10, seed=99)
    held = held_sessions[0]
    pairs = held.labelled()
    truth = np.array([label.vad.as_array() for _, label in pairs])
    features = [item.features for item, _ in pairs]
    trained_mse = float(((predict(model, features) - truth) ** 2).mean())
    untrained_mse = float(((predict(untrained_model(_robot(), 0), features) - truth) ** 2).mean())
    assert trained_mse < 0.5 * untrained_mse


def _robot():  # type: ignore[no-untyped-def]
    from robots.vacuumbot import VacuumBot

    return VacuumBot()


def test_squared_distances_are_the_broadcast_sum_bit_for_bit() -> None:
    from lexicon import emotive_points, load_lexicon
    from vadcli.commands.query import QueryOptions
    from vadcli.queries import squared_distances

    points = emotive_points(load_lexicon(QueryOptions().lexicon), 0.7)
    rng = np.random.default_rng(5)
    for count in (1, 7, 64):
        centres = rng.uniform(-1.0, 1.0, (count, 3))
        expected = ((points[:, None, :] - centres[None]) ** 2).sum(-1)
        found = squared_distances(points, centres)
        assert found.shape == (len(points), count) and np.array_equal(found, expected)
        assert np.array_equal(found.argmin(1), expected.argmin(1))
