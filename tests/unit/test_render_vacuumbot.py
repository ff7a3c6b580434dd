"""Pillow rendering of VacuumBot trajectories: frames, GIFs and strips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from robots.vacuumbot import VacuumBot
from vadcli.errors import InvalidInputError
from vadcli.render.vacuumbot import (
    CART_RGB,
    DUST_RGB,
    draw_frame,
    frame_times,
    frames,
    state_at,
    write_gif,
    write_strip,
)
from vadcli.types import Task, Trajectory

ROBOT = VacuumBot()


def plan(task: Task, controls: np.ndarray, dt: float = 0.2) -> Trajectory:
    return ROBOT.simulate(task, controls, dt)


@pytest.fixture(scope="module")
def trajectory() -> Trajectory:
    task = ROBOT.make_task(start_x=200, dust_x=700)
    controls = ROBOT.initial_controls(task)
    controls[3, 2] = 1.0  # a jump early on
    controls[12, 1] = 0.5  # and an arm swing
    controls[13, 1] = -0.5
    return plan(task, controls)


def pixels_of(image: Image.Image, colour: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of the pixels that have exactly ``colour``."""
    array = np.asarray(image.convert("RGB"))
    rows, cols = np.nonzero(np.all(array == np.array(colour, dtype=np.uint8), axis=-1))
    return rows, cols


def test_frames_have_the_requested_size(trajectory: Trajectory) -> None:
    frame = draw_frame(trajectory, 0.0)
    assert frame.size == (640, 200) and frame.mode == "RGB"
    assert draw_frame(trajectory, 1.0, size=(320, 100)).size == (320, 100)
    assert draw_frame(trajectory, 1.0, size=(1280, 300), caption="joy").size == (1280, 300)


def test_the_dust_is_drawn_at_its_position_on_the_floor(trajectory: Trajectory) -> None:
    frame = draw_frame(trajectory, 0.0)
    rows, cols = pixels_of(frame, DUST_RGB)
    assert rows.size > 10
    expected_x = 700 * 640 / 1280
    assert abs(float(np.median(cols)) - expected_x) <= 2.0
    assert rows.min() > 150  # on the floor, in the lower quarter of the frame


def test_the_cart_moves_between_the_first_and_last_frame(trajectory: Trajectory) -> None:
    first_rows, first_cols = pixels_of(draw_frame(trajectory, 0.0), CART_RGB)
    _, last_cols = pixels_of(draw_frame(trajectory, trajectory.duration_s), CART_RGB)
    assert first_cols.size > 500 and last_cols.size > 500
    travel_px = (trajectory.states[-1, 0] - trajectory.states[0, 0]) * 640 / 1280
    assert float(np.mean(last_cols) - np.mean(first_cols)) == pytest.approx(travel_px, abs=4.0)
    # At the top of the jump the cart is drawn higher up.
    peak_time = float(trajectory.times[int(np.argmax(trajectory.states[:, 2]))])
    peak_rows, _ = pixels_of(draw_frame(trajectory, peak_time), CART_RGB)
    rise_px = trajectory.states[:, 2].max() * 640 / 1280
    assert float(np.mean(first_rows) - np.mean(peak_rows)) == pytest.approx(rise_px, abs=3.0)


def test_states_are_interpolated_linearly_in_time(trajectory: Trajectory) -> None:
    middle = 0.5 * (trajectory.times[4] + trajectory.times[5])
    np.testing.assert_allclose(
        state_at(trajectory, middle), 0.5 * (trajectory.states[4] + trajectory.states[5])
    )
    np.testing.assert_allclose(state_at(trajectory, -1.0), trajectory.states[0])
    np.testing.assert_allclose(state_at(trajectory, 1e6), trajectory.states[-1])
    halfway = draw_frame(trajectory, 2.5)
    _, cols = pixels_of(halfway, CART_RGB)
    assert float(np.mean(cols)) == pytest.approx(state_at(trajectory, 2.5)[0] * 0.5, abs=3.0)


def test_a_caption_is_drawn(trajectory: Trajectory) -> None:
    plain = np.asarray(draw_frame(trajectory, 1.0))
    captioned = np.asarray(draw_frame(trajectory, 1.0, caption="target joy, VAD (+0.80, +0.50, +0.20)"))
    changed_rows = np.nonzero(np.any(plain != captioned, axis=(1, 2)))[0]
    assert changed_rows.size > 0
    assert changed_rows.max() < 30  # only the caption band changes


def test_frames_follow_real_time(trajectory: Trajectory) -> None:
    times = frame_times(trajectory, 10)
    assert times[0] == 0.0 and times[-1] == pytest.approx(trajectory.duration_s)
    assert len(times) == round(trajectory.duration_s * 10) + 1
    images = frames(trajectory, 10, (320, 100))
    assert len(images) == len(times)
    assert all(image.size == (320, 100) for image in images)


def test_a_gif_reads_back_with_every_frame(tmp_path: Path) -> None:
    task = ROBOT.make_task(start_x=300, dust_x=600)
    short = plan(task, ROBOT.initial_controls(task))
    path = write_gif(short, tmp_path / "out" / "short.gif", fps=10, caption="calm")
    assert path.exists()
    expected = len(frame_times(short, 10))
    with Image.open(path) as gif:
        assert gif.format == "GIF"
        assert gif.size == (640, 200)
        durations = []
        for frame in ImageSequence.Iterator(gif):
            durations.append(frame.info["duration"])
            final = frame.convert("RGB")
    assert len(durations) == expected
    assert durations[:-1] == [100] * (expected - 1)
    assert durations[-1] == 1000  # the last frame is held a second
    # The cart's final position is visible in the last frame (cart-coloured pixels near its x).
    array = np.asarray(final).astype(int)
    distance = np.abs(array - np.array(CART_RGB)).sum(axis=-1)
    cols = np.nonzero(distance < 12)[1]
    assert float(np.mean(cols)) == pytest.approx(short.states[-1, 0] * 0.5, abs=4.0)


def test_a_strip_stacks_labelled_frames(trajectory: Trajectory, tmp_path: Path) -> None:
    path = write_strip(trajectory, tmp_path / "strip.png", frames=4, caption="joy")
    with Image.open(path) as strip:
        assert strip.format == "PNG"
        width, height = strip.size
        assert width == 640
        assert height > 4 * 200
        array = np.asarray(strip.convert("RGB"))
    # Each stacked frame shows the cart.
    mask = np.all(array == np.array(CART_RGB, dtype=np.uint8), axis=-1)
    header = height - (4 * 200 + 3 * 4)
    for index in range(4):
        top = header + index * 204
        assert mask[top : top + 200].sum() > 500
    no_caption = write_strip(trajectory, tmp_path / "plain.png", frames=2)
    with Image.open(no_caption) as strip:
        assert strip.size == (640, 2 * 200 + 4)


def test_invalid_arguments(trajectory: Trajectory, tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError):
        draw_frame(trajectory, 0.0, size=(10, 10))
    with pytest.raises(InvalidInputError):
        draw_frame(trajectory, float("nan"))
    with pytest.raises(InvalidInputError):
        frame_times(trajectory, 0)
    with pytest.raises(InvalidInputError):
        write_strip(trajectory, tmp_path / "none.png", frames=0)


def test_a_full_disk_during_an_export_keeps_the_earlier_file(
    trajectory: Trajectory, tmp_path: Path, monkeypatch
) -> None:
    import os

    from vadcli.errors import OutputError
    from vadcli.exports import write_json, write_waypoints_csv

    gif, png, csv, summary = (tmp_path / name for name in ("m.gif", "m.png", "m.csv", "m.json"))
    write_gif(trajectory, gif, fps=5)
    write_strip(trajectory, png, frames=2)
    write_waypoints_csv(list(ROBOT.spec.state_names), list(ROBOT.spec.control_names), trajectory, csv)
    write_json({"vad": [0.1, 0.2, 0.3]}, summary)
    before = {path: path.read_bytes() for path in (gif, png, csv, summary)}
    assert csv.read_text().splitlines()[0].startswith("time_s,")

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    for write, path in (
        (lambda: write_gif(trajectory, gif, fps=10), gif),
        (lambda: write_strip(trajectory, png, frames=3), png),
        (lambda: write_waypoints_csv(["a"] * 6, ["b"] * 3, trajectory, csv), csv),
        (lambda: write_json({"vad": []}, summary), summary),
    ):
        with pytest.raises(OutputError, match=rf"{path.name}: cannot write \(No space left on device\)"):
            write()
    assert {path: path.read_bytes() for path in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.gif", "m.json", "m.png"]
