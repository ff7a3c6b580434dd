"""Symmetries of the robots' worlds (``feature_symmetries``) and training with them (``--augment``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.cassie import Cassie
from robots.vacuumbot import VacuumBot
from robots.vacuumbot.model import SHIFT_REACH, STATE_HIGH, STATE_LOW, WORLD_WIDTH
from tests.helpers import one_line_error, vad
from vadcli.commands import train
from vadcli.commands.train import TrainOptions, augmented
from vadcli.errors import InvalidOptionError
from vadcli.model.records import predict
from vadcli.session.io import write_session
from vadcli.session.model import Label, Session, StoredTrajectory
from vadcli.types import Trajectory


def _random_motion(robot: VacuumBot, start: float, dust: float, seed: int) -> tuple[np.ndarray, object]:
    rng = np.random.default_rng(seed)
    task = robot.make_task(start, dust)
    # Gentle pushes of the cart (it stays inside the room), any arm and thrust commands.
    controls = rng.uniform(-1.0, 1.0, size=(robot.horizon(task), 3)) * [0.15, 1.0, 1.0]
    return controls, robot.simulate(task, controls, 0.25)


def test_vacuumbot_mirror_is_the_motion_seen_from_the_other_side() -> None:
    robot = VacuumBot()
    controls, motion = _random_motion(robot, 300.0, 900.0, seed=1)
    # The mirrored task, driven by the mirrored controls (the cart and the arm the other way).
    mirrored = robot.simulate(
        robot.make_task(WORLD_WIDTH - 300.0, WORLD_WIDTH - 900.0), controls * [-1, -1, 1], 0.25
    )
    states = motion.states
    expected = np.column_stack(
        [
            WORLD_WIDTH - states[:, 0],
            math.pi - states[:, 1],
            states[:, 2],
            -states[:, 3],
            -states[:, 4],
            states[:, 5],
        ]
    )
    np.testing.assert_allclose(mirrored.states, expected, rtol=0, atol=1e-9)
    (transformed,) = robot.feature_symmetries["mirror"](robot.features(motion))
    np.testing.assert_allclose(transformed, robot.features(mirrored), rtol=0, atol=1e-12)
    assert robot.perceive(mirrored).as_array() == pytest.approx(robot.perceive(motion).as_array(), abs=1e-12)
    assert robot.success_error(mirrored) == pytest.approx(robot.success_error(motion), abs=1e-9)


def test_vacuumbot_shift_moves_the_motion_sideways_within_the_room() -> None:
    robot = VacuumBot()
    controls, motion = _random_motion(robot, 500.0, 800.0, seed=2)
    features = robot.features(motion)
    copies = robot.feature_symmetries["shift"](features)
    assert len(copies) == 2
    shifts = [float(copy[0, 6] - features[0, 6]) * WORLD_WIDTH for copy in copies]
    assert shifts[0] < -100 < 100 < shifts[1]
    span = STATE_HIGH[0] - STATE_LOW[0]
    for copy, shift in zip(copies, shifts, strict=True):
        # The same controls from the shifted start give the shifted features: the floor is the same
        # everywhere and the cart stays inside the room.
        moved = robot.simulate(robot.make_task(500.0 + shift, 800.0 + shift), controls, 0.25)
        np.testing.assert_allclose(copy, robot.features(moved), rtol=0, atol=1e-9)
        assert robot.perceive(moved).as_array() == pytest.approx(robot.perceive(motion).as_array(), abs=1e-12)
        x = copy[:, 0] * span + STATE_LOW[0]
        assert x.min() >= STATE_LOW[0] - 1e-9 and x.max() <= STATE_HIGH[0] + 1e-9
        assert 128.0 - 1e-9 <= copy[0, 6] * WORLD_WIDTH <= 1151.0 + 1e-9
    # Each side moves by its share of the room left: to the wall or the end of the dust's range.
    x = features[:, 0] * span + STATE_LOW[0]
    dust = features[0, 6] * WORLD_WIDTH
    room = [min(x.min() - STATE_LOW[0], dust - 128.0), min(STATE_HIGH[0] - x.max(), 1151.0 - dust)]
    assert -shifts[0] == pytest.approx(SHIFT_REACH * room[0], abs=1e-9)
    assert shifts[1] == pytest.approx(SHIFT_REACH * room[1], abs=1e-9)


def test_cassie_mirror_is_the_motion_reflected_in_the_x_z_plane() -> None:
    robot = Cassie()
    rng = np.random.default_rng(3)
    controls = rng.normal(0.0, 0.3, size=(20, 6))
    start = np.zeros(12)
    start[2] = 0.98
    start[3:6] = rng.normal(0.0, 0.2, size=3)
    start[6:] = rng.normal(0.0, 0.05, size=6)
    flip = np.array([1, -1, 1, 1, -1, 1, -1, 1, -1, -1, 1, -1], dtype=float)  # y, roll, yaw and rates
    push = np.concatenate([flip[3:6], flip[9:]])  # the accelerations of the velocity rows
    states = robot.rollout(start, controls, np.full(20, 0.05))
    mirrored = robot.rollout(start * flip, controls * push, np.full(20, 0.05))
    np.testing.assert_allclose(mirrored, states * flip, rtol=0, atol=1e-12)
    task = robot.sample_task(np.random.default_rng(0))
    motion = Trajectory(task=task, states=states, controls=controls, dts=np.full(20, 0.05))
    image = Trajectory(task=task, states=mirrored, controls=controls * push, dts=np.full(20, 0.05))
    (transformed,) = robot.feature_symmetries["mirror"](robot.features(motion))
    np.testing.assert_allclose(transformed, robot.features(image), rtol=0, atol=1e-12)
    assert robot.perceive(image).as_array() == pytest.approx(robot.perceive(motion).as_array(), abs=1e-12)


def test_augmented_training_set_layout() -> None:
    robot = VacuumBot()
    features = [robot.features(_random_motion(robot, 200.0 + 100 * i, 900.0, seed=i)[1]) for i in range(3)]
    targets = np.arange(9.0).reshape(3, 3)
    jobs = [("vad", [0, 1, 2], targets), ("vad.1", [0, 0, 2], targets[[0, 0, 2]])]
    out, grown = augmented(robot, features, jobs, ("mirror", "shift"), 3)
    # original, mirror, then each of them shifted left and right: six copies of three trajectories
    assert len(out) == 18
    mirror, shift = robot.feature_symmetries["mirror"], robot.feature_symmetries["shift"]
    np.testing.assert_array_equal(out[3 + 1], mirror(features[1])[0])
    np.testing.assert_array_equal(out[2 * 3 + 2], shift(features[2])[0])
    np.testing.assert_array_equal(out[5 * 3 + 0], shift(mirror(features[0])[0])[1])
    assert grown[0][1] == list(range(18))
    assert grown[1][1] == [j * 3 + i for j in range(6) for i in (0, 0, 2)]
    np.testing.assert_array_equal(grown[1][2], np.concatenate([targets[[0, 0, 2]]] * 6))
    with pytest.raises(InvalidOptionError, match=r"'spin' is not a symmetry of this robot .*mirror, shift"):
        augmented(robot, features, jobs, ("spin",), 3)


def _labelled(robot: VacuumBot, count: int, seed: int) -> Session:
    items = []
    rng = np.random.default_rng(seed)
    for i in range(count):
        start = float(rng.uniform(0.0, 1200.0))
        dust = float(rng.integers(128, 1152))
        while abs(dust - start) <= 220.0:
            dust = float(rng.integers(128, 1152))
        motion = _random_motion(robot, start, dust, seed=1000 * seed + i)[1]
        items.append(
            StoredTrajectory(
                trajectory=motion, features=robot.features(motion), origin="query", round=0, seed=seed
            )
        )
    session = Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()).with_trajectories(items)
    labels = (Label(trajectory=t.uid, vad=robot.perceive(t.trajectory), source="simulated") for t in items)
    return session.with_labels(labels).with_history("test", options={"count": count}, seed=seed)


def test_training_with_the_mirror_makes_the_model_read_mirrored_motions_alike() -> None:
    robot = VacuumBot()
    labels = _labelled(robot, 12, seed=0)
    held_out = [t.features for t in _labelled(robot, 20, seed=1).trajectories]
    mirrored = [robot.feature_symmetries["mirror"](f)[0] for f in held_out]
    gaps = {}
    for augment in ((), ("mirror",)):
        model = train.run([labels], TrainOptions(iterations=800, augment=augment)).model
        assert model is not None
        gaps[augment] = float(np.abs(predict(model, held_out) - predict(model, mirrored)).mean())
        assert model.training.get("augment", []) == list(augment)
        assert model.training["labels"] == 12
    # Trained on each motion and its mirror image, the model reads the two alike; without, it does not.
    assert gaps[("mirror",)] < 0.5 * gaps[()], gaps
    assert gaps[()] > 0.02, gaps


def test_vad_train_refuses_an_unknown_symmetry(tmp_path) -> None:
    path = tmp_path / "labels.h5"
    write_session(_labelled(VacuumBot(), 3, seed=0), path)
    result = vad("train", str(path), "--augment", "spin", "-o", str(tmp_path / "model.h5"))
    one_line_error(result, "'spin' is not a symmetry of this robot", "mirror, shift")
    assert not (tmp_path / "model.h5").exists()


def test_comparison_lines_name_the_symmetries_a_sweep_trained_with() -> None:
    from vadcli.experiment_plot import line_labels

    older = {"teacher": "paper", "ensemble": 5}  # written before augment existed
    plain = {**older, "augment": []}
    mirrored = {**older, "augment": ["mirror"]}
    both = {**older, "augment": ["mirror", "shift"]}
    assert line_labels([older, plain], ["a", "b"]) == ["a", "b"]
    assert line_labels([plain, mirrored, both], ["a", "b", "c"]) == [
        "no symmetries",
        "trained with mirror",
        "trained with mirror, shift",
    ]
    single = {"teacher": "paper", "ensemble": 1, "augment": ["mirror"]}
    assert line_labels([plain, single], ["a", "b"]) == [
        "K = 5",
        "trained with mirror",
    ]  # K = 1 is the default


def test_a_comparisons_title_names_a_robot_other_than_vacuumbot() -> None:
    from vadcli.experiment_plot import shared_title

    cassie = {"robot": "cassie", "teacher": "paper"}
    assert shared_title([cassie, {**cassie, "augment": ["mirror"]}]) == "robot cassie, teacher paper"
    assert shared_title([{"teacher": "paper"}, {"robot": "vacuumbot", "teacher": "paper"}]) == "teacher paper"
    assert shared_title([cassie, {"robot": "vacuumbot", "teacher": "paper"}]) == "teacher paper"
    assert shared_title([cassie, {**cassie, "teacher": "noisy"}]) == "robot cassie"
    assert (
        shared_title([{"robot": "x\x1b[2J"}]) == "robot x\\x1b[2J, teacher paper"
    )  # a stranger's name, escaped
