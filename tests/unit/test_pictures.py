"""What the pictures hold: the whole robot, goal and cones inside the panel at every time, for tasks at
the workspace's extremes; and the demo's captions, which name the target and the simulated reading."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image, ImageDraw

from robots.cassie.model import Cassie
from robots.vacuumbot import VacuumBot
from robots.vacuumbot.model import STATE_HIGH, STATE_LOW
from vadcli.commands.demo import emotion_caption
from vadcli.render import cassie, vacuumbot
from vadcli.render.common import fit_text, font
from vadcli.types import VAD, Trajectory

CASSIE = Cassie()
VACUUMBOT = VacuumBot()


def colour_box(image: Image.Image, colour: tuple[int, int, int], columns: slice) -> tuple[int, int, int, int]:
    """(top, left, bottom, right) of the pixels of exactly ``colour`` among ``columns``; fails if none."""
    array = np.asarray(image.convert("RGB"))[:, columns]
    rows, cols = np.nonzero(np.all(array == np.array(colour, dtype=np.uint8), axis=-1))
    assert rows.size > 0, f"no pixel of colour {colour}"
    offset = columns.start or 0
    return int(rows.min()), int(cols.min()) + offset, int(rows.max()), int(cols.max()) + offset


def striding(goal: tuple[float, float], cones: list[tuple[float, float]], facing: float = 0.0) -> Trajectory:
    """Cassie walking straight at the goal at a brisk pace (the heading ``facing`` rad off its way:
    pi/2 sidesteps), still striding when it gets there, so its next foot lands beyond the goal: a
    double integrator rollout, no solver."""
    task = CASSIE.make_task(goal, cones)
    direction = np.asarray(goal) / np.linalg.norm(goal)
    steps, ramp, dt = 18, 6, 0.05
    speed = float(np.linalg.norm(goal)) / (steps * dt - ramp * dt / 2)
    controls = np.zeros((steps, 6))
    controls[:ramp, :2] = speed / (ramp * dt) * direction
    start = CASSIE.initial_state(task)
    start[8] = float(np.arctan2(direction[1], direction[0])) + facing
    states = CASSIE.rollout(start, controls, np.full(steps, dt))
    return Trajectory(task=task, states=states, controls=controls, dts=np.full(steps, dt))


def cassie_top_panel(size: tuple[int, int]) -> tuple[int, int, int, int]:
    """(top, left, bottom, right) of the top view's panel, its outline included."""
    band = max(16, round(size[1] * cassie.BAND_SHARE))
    return band + 4, 4, size[1] - 4, size[0] // 2 - 4


def assert_inside(box: tuple[int, int, int, int], panel: tuple[int, int, int, int], what: str) -> None:
    top, left, bottom, right = box
    p_top, p_left, p_bottom, p_right = panel
    assert p_top + 2 < top and bottom < p_bottom - 2 and p_left + 2 < left and right < p_right - 2, (
        f"{what} at rows {top}..{bottom}, columns {left}..{right} touches the panel "
        f"rows {p_top}..{p_bottom}, columns {p_left}..{p_right}"
    )


# Goals at the sampler's extremes (|x|, |y| = 1.5 m), cones at the far corners; walking forwards and
# sidestepping (the stance feet then land well beside the path).
EXTREME_TASKS = [
    ((0.6, -1.5), [(-0.6, -0.9), (1.0, 0.4)], 0.0),
    ((0.6, -1.5), [(-0.6, -0.9), (1.0, 0.4)], np.pi / 2),
    ((1.5, 1.5), [(-1.5, 1.5), (1.5, -1.5)], -np.pi / 2),
    ((-1.5, 0.3), [(0.2, 1.5), (-0.4, -1.5)], 0.0),
]


@pytest.mark.parametrize(("goal", "cones", "facing"), EXTREME_TASKS)
def test_cassie_top_view_holds_the_robot_goal_and_cones_at_every_time(
    goal: tuple[float, float], cones: list[tuple[float, float]], facing: float
) -> None:
    trajectory = striding(goal, cones, facing)
    size = cassie.DEFAULT_SIZE
    panel = cassie_top_panel(size)
    left_half = slice(0, size[0] // 2)
    first = cassie.draw_frame(trajectory, 0.0)
    assert_inside(colour_box(first, cassie.GOAL_RGB, left_half), panel, "the goal")
    assert_inside(colour_box(first, cassie.KEEP_OUT_EDGE_RGB, left_half), panel, "the keep-out circles")
    for time_s in (0.5 * trajectory.duration_s, trajectory.duration_s):
        frame = cassie.draw_frame(trajectory, time_s)
        for colour, what in (
            (cassie.PELVIS_RGB, "the pelvis"),
            (cassie.LEFT_LEG_RGB, "the left leg"),
            (cassie.RIGHT_LEG_RGB, "the right leg and the trace"),
        ):
            assert_inside(colour_box(frame, colour, left_half), panel, f"{what} at t = {time_s:.2f} s")


@pytest.mark.parametrize(
    ("start_x", "dust_x"),
    [(1250.0, 300.0), (float(STATE_HIGH[0]), 0.0), (float(STATE_LOW[0]), 1280.0)],
)
def test_vacuumbot_frames_hold_the_cart_arm_and_dust_at_the_world_edges(
    start_x: float, dust_x: float
) -> None:
    task = VACUUMBOT.make_task(start_x, dust_x)
    trajectory = VACUUMBOT.simulate(task, VACUUMBOT.initial_controls(task), 0.2)
    width, height = vacuumbot.DEFAULT_SIZE
    frame_box = (0, 0, height, width)
    for time_s in (0.0, trajectory.duration_s):
        frame = vacuumbot.draw_frame(trajectory, time_s)
        for colour, what in (
            (vacuumbot.CART_RGB, "the cart"),
            (vacuumbot.ARM_RGB, "the arm"),
            (vacuumbot.DUST_RGB, "the dust"),
        ):
            _, left, _, right = colour_box(frame, colour, slice(0, width))
            assert left > 0 and right < width - 1, (
                f"{what} touches the frame's side at t = {time_s}: {frame_box}"
            )


def test_vacuumbot_view_is_the_world_when_everything_is_inside_it() -> None:
    task = VACUUMBOT.make_task(200.0, 700.0)
    trajectory = VACUUMBOT.simulate(task, VACUUMBOT.initial_controls(task), 0.2)
    assert vacuumbot.view_range(trajectory) == (0.0, 1280.0)
    low, high = vacuumbot.view_range(
        VACUUMBOT.simulate(VACUUMBOT.make_task(1250.0, 300.0), np.zeros((3, 3)), 0.2)
    )
    assert low == 0.0 and high == pytest.approx(1250.0 + 90.0 + vacuumbot.VIEW_MARGIN)


def test_the_demo_caption_names_the_target_and_the_simulated_reading() -> None:
    caption = emotion_caption("joy", VAD(0.98, 0.96, 0.94), np.array([0.512, -0.4, 0.0]))
    assert caption == "joy: target V+0.98 A+0.96 D+0.94 · simulated human reads V+0.51 A-0.40 D+0.00"
    assert emotion_caption("calm", None, np.zeros(3)) == "calm: simulated human reads V+0.00 A+0.00 D+0.00"


def test_a_caption_too_wide_for_its_band_keeps_its_first_part_whole() -> None:
    caption = emotion_caption("joy", VAD(0.98, 0.96, 0.94), np.array([0.5, 0.4, 0.3]))
    draw = ImageDraw.Draw(Image.new("RGB", (10, 10)))
    text_font = font(13)
    assert fit_text(draw, caption, 600, text_font) == caption
    assert fit_text(draw, caption, 300, text_font) == "joy: target V+0.98 A+0.96 D+0.94"
    cut = fit_text(draw, caption, 60, text_font)
    assert cut.endswith("…") and caption.startswith(cut[:-1])


def test_default_size_frames_show_the_whole_caption() -> None:
    caption = emotion_caption("sadness", VAD(-0.9, -0.5, -0.6), np.array([-0.5, -0.4, -0.3]))
    for module, size in ((vacuumbot, vacuumbot.DEFAULT_SIZE), (cassie, cassie.DEFAULT_SIZE)):
        band = max(16, round(size[1] * module.BAND_SHARE)) * 2
        draw = ImageDraw.Draw(Image.new("RGB", (10, 10)))
        text_font = font(max(8, round(band * 0.55)))
        label = draw.textlength("t = 10.00 s", font=text_font)
        room = 2 * size[0] - 3 * band * 0.35 - label
        assert fit_text(draw, caption, room, text_font) == caption
