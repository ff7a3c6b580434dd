"""Simulated teachers (``vadcli.teachers``): readings, perception and response components, seeding."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from robots.toy import ToyRobot
from robots.vacuumbot import VacuumBot
from vadcli.errors import InvalidOptionError
from vadcli.evaluation import SimulatedEvaluator
from vadcli.teachers import parse_teacher, windows
from vadcli.types import Trajectory

ROBOT = VacuumBot()


def motions(count: int) -> list[Trajectory]:
    """Distinct VacuumBot motions: random tasks, the warm start's controls plus random smooth ones."""
    return list(_motions()[:count])


@cache
def _motions() -> tuple[Trajectory, ...]:
    rng = np.random.default_rng(0)
    out = []
    for _ in range(200):
        task = ROBOT.sample_task(rng)
        controls = ROBOT.initial_controls(task)
        wobble = np.cumsum(rng.normal(0.0, 0.4, controls.shape), axis=0)
        out.append(ROBOT.simulate(task, np.clip(controls + wobble, -1, 1), float(rng.uniform(0.1, 0.4))))
    return tuple(out)


def toy_motion(seed: int) -> Trajectory:
    robot = ToyRobot()
    task = robot.sample_task(np.random.default_rng(seed))
    rng = np.random.default_rng(seed)
    steps = 12
    velocity = np.cumsum(rng.uniform(-0.3, 0.3, steps))
    states = np.zeros((steps + 1, 2))
    states[1:, 1] = velocity
    states[1:, 0] = np.cumsum(velocity * 0.1)
    return Trajectory(
        task=task, states=states, controls=rng.uniform(-1, 1, (steps, 1)), dts=np.full(steps, 0.1)
    )


def test_names_read_back_to_the_same_teacher_and_labeller_names_keep_the_seed() -> None:
    teacher = parse_teacher("peak-end:window=0.5+coupled+noisy:sigma=0.2+slider7", seed=9)
    assert teacher.name == "peak-end(window=0.5)+coupled(weight=0.4)+noisy(sigma=0.2)+slider(points=7)"
    assert parse_teacher(teacher.name, seed=9) == teacher
    assert teacher.labeller == f"teacher:{teacher.name};seed=9"
    assert parse_teacher(teacher.labeller) == teacher
    assert teacher.perception_name == "peak-end(window=0.5)+coupled(weight=0.4)"
    assert parse_teacher("noisy").name == "paper+noisy(sigma=0.5)"  # a reading is implied
    assert not teacher.noiseless and parse_teacher("vivid").noiseless
    assert teacher.short_name == "peak-end(window=0.5)+coupled+noisy(sigma=0.2)+slider7"
    assert parse_teacher("noisy+slider:points=5").short_name == "noisy+slider(points=5)"


def test_the_paper_teacher_is_the_robots_simulated_human_on_every_robot() -> None:
    paper = parse_teacher("paper", seed=4)
    for motion in motions(5):
        assert paper.answer(ROBOT, motion) == ROBOT.perceive(motion)
    toy = ToyRobot()
    for seed in range(3):
        motion = toy_motion(seed)
        assert paper.answer(toy, motion) == toy.perceive(motion)


def test_noise_has_the_asked_spread_is_seeded_and_keyed_by_the_motion_not_the_order() -> None:
    teacher = parse_teacher("noisy:sigma=0.1", seed=3)
    items = motions(120)
    answers = np.array([teacher.answer(ROBOT, m).as_array() for m in items])
    truth = np.array([ROBOT.perceive(m).as_array() for m in items])
    inside = np.abs(truth) < 0.7  # away from the clipping at ±1
    errors = (answers - truth)[inside]
    assert errors.size > 100
    assert 0.08 < errors.std() < 0.12 and abs(errors.mean()) < 0.03
    again = np.array([teacher.answer(ROBOT, m).as_array() for m in reversed(items)])[::-1]
    assert np.array_equal(answers, again)
    other = np.array([parse_teacher("noisy:sigma=0.1", seed=4).answer(ROBOT, m).as_array() for m in items])
    assert not np.allclose(answers, other)
    assert all(teacher.perceive(ROBOT, m) == ROBOT.perceive(m) for m in items[:5])  # the noiseless notion


def test_slider_answers_lie_on_the_grid_nearest_the_perception() -> None:
    teacher = parse_teacher("slider7")
    for motion in motions(30):
        answer = teacher.answer(ROBOT, motion).as_array()
        truth = ROBOT.perceive(motion).as_array()
        position = (answer + 1.0) * 3.0
        assert np.allclose(position, np.round(position), atol=1e-12)
        assert np.all(np.abs(answer - truth) <= 1.0 / 3.0 + 1e-12)


def test_lapses_answer_at_random_at_their_rate() -> None:
    items = motions(200)
    truth = np.array([ROBOT.perceive(m).as_array() for m in items])
    for rate, low, high in ((0.0, 0.0, 0.0), (0.1, 0.04, 0.17), (1.0, 1.0, 1.0)):
        teacher = parse_teacher(f"lapses:rate={rate}", seed=1)
        answers = np.array([teacher.answer(ROBOT, m).as_array() for m in items])
        lapsed = np.any(answers != truth, axis=1).mean()
        assert low <= lapsed <= high, (rate, lapsed)
    everything = np.array([parse_teacher("lapses:rate=1").answer(ROBOT, m).as_array() for m in items])
    assert abs(everything.mean()) < 0.1 and everything.std() > 0.5  # uniform in [-1, 1]


def test_compressed_and_offset_ranges() -> None:
    for motion in motions(10):
        truth = ROBOT.perceive(motion).as_array()
        compressed = parse_teacher("compressed:scale=0.5").answer(ROBOT, motion).as_array()
        offset = parse_teacher("offset:shift=0.3").answer(ROBOT, motion).as_array()
        assert np.allclose(compressed, 0.5 * truth)
        assert np.allclose(offset, np.clip(truth + 0.3, -1, 1))
        assert parse_teacher("offset").perceive(ROBOT, motion) == ROBOT.perceive(motion)


def test_other_perception_functions() -> None:
    items = motions(20)
    whole = parse_teacher("peak-end:window=1")  # one window, the whole motion: the paper's reading
    coupled = parse_teacher("coupled:weight=0.5")
    vivid = parse_teacher("vivid:gain=2")
    peak_end = parse_teacher("peak-end")
    differs = 0
    for motion in items:
        truth = ROBOT.perceive(motion).as_array()
        assert np.allclose(whole.perceive(ROBOT, motion).as_array(), truth)
        v, a, d = truth
        assert np.allclose(coupled.perceive(ROBOT, motion).as_array(), [(v + d) / 2, a, (d + a) / 2])
        assert np.allclose(vivid.perceive(ROBOT, motion).as_array(), np.tanh(2 * truth) / np.tanh(2))
        reading = peak_end.perceive(ROBOT, motion).as_array()
        parts = np.array([ROBOT.perceive(w).as_array() for w in windows(motion, 0.25)])
        assert np.all(reading >= parts.min(0) - 1e-12) and np.all(reading <= parts.max(0) + 1e-12)
        assert np.allclose(reading[1], (parts[np.argmax(np.abs(parts[:, 1])), 1] + parts[-1, 1]) / 2)
        differs += not np.allclose(reading, truth, atol=0.05)
    assert differs >= 10  # a different mapping, not the paper's in disguise


def test_windows_cover_the_motion_with_the_state_before_each() -> None:
    motion = motions(1)[0]
    parts = windows(motion, 0.25)
    width = round(0.25 * motion.steps)
    assert len(parts) == motion.steps - width + 1
    assert all(p.steps == width for p in parts)
    assert np.array_equal(parts[-1].states, motion.states[-width - 1 :])


def test_the_evaluator_scores_against_the_teachers_noiseless_perception() -> None:
    noisy = parse_teacher("coupled+noisy:sigma=0.8+lapses", seed=2)
    evaluator = SimulatedEvaluator(ROBOT, teacher=noisy)
    assert evaluator.name == "teacher:paper+coupled(weight=0.4)"
    for motion in motions(5):
        assert evaluator.perceive(motion) == parse_teacher("coupled").perceive(ROBOT, motion)
    assert SimulatedEvaluator(ROBOT).perceive(motions(1)[0]) == ROBOT.perceive(motions(1)[0])


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "needs a name"),
        ("bogus", "unknown component 'bogus'"),
        ("noisy+coupled", "put it before the response components"),
        ("paper+peak-end", "can only come first"),
        ("noisy:sigma=-1", "noisy:sigma must lie in [0, 5]"),
        ("noisy:sigma=nan", "must lie in"),
        ("noisy:sigma=abc", "must be a number"),
        ("noisy:mu=1", "has no parameter 'mu'"),
        ("slider:points=6.5", "must be a whole number"),
        ("noisy++slider7", "an empty component"),
        ("teacher:paper;seed=x", "not a whole number"),
    ],
)
def test_bad_teachers_are_one_line_option_errors(text: str, fragment: str) -> None:
    with pytest.raises(InvalidOptionError) as caught:
        parse_teacher(text)
    assert fragment in str(caught.value) and "\n" not in str(caught.value)
