"""Exports a robot stack reads: unit-carrying CSV/JSON, resampling by the robot's own interpolation,
ROS 2 bags read back with rosbags, Cassie's files, and the one export rule (``write_output``)."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from robots.base import sample_constant_acceleration
from robots.cassie import Cassie
from robots.vacuumbot import VacuumBot
from tests.helpers import small_session
from vadcli.errors import InvalidOptionError, OutputError
from vadcli.exports import columns, samples, write_output
from vadcli.session.io import write_session
from vadcli.session.model import Session, StoredTrajectory
from vadcli.types import VAD


def cassie_session(count: int = 2) -> Session:
    robot = Cassie()
    items = []
    for i in range(count):
        task = robot.make_task([1.5 + 0.2 * i, 0.3], [[0.7, -0.6], [0.6, 1.0]])
        trajectory = replace(robot.initial_guess(task), target=VAD(0.5, -0.2, 0.1))
        items.append(
            StoredTrajectory(
                trajectory=trajectory, features=robot.features(trajectory), target_name=f"calm {i}"
            )
        )
    return Session(robot="cassie", robot_spec=robot.spec.as_dict()).with_trajectories(items)


# ------------------------------------------------------------------------------- columns, units
def test_columns_carry_the_robots_units() -> None:
    vacuumbot = [c.name for c in columns(VacuumBot(), VacuumBot.spec.as_dict())]
    assert vacuumbot == [
        "time_s", "x_px", "theta_rad", "y_px", "dx_px_s", "dtheta_rad_s", "dy_px_s", "u_x", "u_theta", "u_y",
    ]  # fmt: skip
    cassie = [c.name for c in columns(Cassie(), Cassie.spec.as_dict())]
    assert cassie[:13] == [
        "time_s", "x_m", "y_m", "z_m", "dx_m_s", "dy_m_s", "dz_m_s", "roll_rad", "pitch_rad", "yaw_rad",
        "droll_rad_s", "dpitch_rad_s", "dyaw_rad_s",
    ]  # fmt: skip
    assert cassie[13:] == [
        "ddx_m_s2",
        "ddy_m_s2",
        "ddz_m_s2",
        "ddroll_rad_s2",
        "ddpitch_rad_s2",
        "ddyaw_rad_s2",
    ]
    from vadcli.render.cassie import CSV_COLUMNS

    assert tuple(cassie[:13]) == CSV_COLUMNS  # the pelvis CSV and the generic export agree


# ------------------------------------------------------------------------------------ resampling
@pytest.mark.parametrize("robot", [VacuumBot(), Cassie()], ids=["vacuumbot", "cassie"])
def test_interpolation_is_exact_at_waypoints_and_follows_the_dynamics_between(robot: object) -> None:
    session = small_session(1, labelled=False) if isinstance(robot, VacuumBot) else cassie_session(1)
    trajectory = session.trajectories[0].trajectory
    at_knots = samples(robot, trajectory)
    states, _ = sample_constant_acceleration(
        trajectory, robot.position_rows, robot.velocity_rows, robot.interval_accelerations(trajectory),  # type: ignore[attr-defined]
        trajectory.times,
    )  # fmt: skip
    assert np.array_equal(states, trajectory.states) and np.array_equal(at_knots.states, trajectory.states)
    # Between waypoints: the robot's own dynamics run for part of an interval give the same state.
    k, share = trajectory.steps // 2, 0.37
    partial = trajectory.dts[k] * share
    between, _ = sample_constant_acceleration(
        trajectory, robot.position_rows, robot.velocity_rows, robot.interval_accelerations(trajectory),  # type: ignore[attr-defined]
        np.array([trajectory.times[k] + partial]),
    )  # fmt: skip
    if isinstance(robot, Cassie):
        expected = Cassie.rollout(trajectory.states[k], trajectory.controls[k : k + 1], np.array([partial]))[
            1
        ]
    else:
        import torch

        expected = robot.rollout(
            torch.tensor(trajectory.states[k])[None],
            torch.tensor(trajectory.controls[k : k + 1])[None],
            torch.tensor([partial], dtype=torch.float64),
            torch.ones(1, 1, dtype=torch.bool),
        )[0, 1].numpy()
    np.testing.assert_allclose(between[0], expected, rtol=1e-9, atol=1e-9)


def test_a_rate_samples_the_grid_and_ends_at_the_final_waypoint() -> None:
    session = small_session(1, labelled=False)
    trajectory = session.trajectories[0].trajectory
    sampled = samples(VacuumBot(), trajectory, rate_hz=50.0)
    assert sampled.times[0] == 0.0 and sampled.times[-1] == trajectory.times[-1]
    np.testing.assert_allclose(np.diff(sampled.times[:-1]), 0.02, atol=1e-12)
    assert np.array_equal(sampled.states[0], trajectory.states[0])
    assert np.array_equal(sampled.states[-1], trajectory.states[-1])
    # every 10th sample at 50 Hz lands on a 0.2 s waypoint: exactly the stored state
    on_knots = np.isin(sampled.times, trajectory.times)
    assert on_knots.sum() == trajectory.steps + 1
    assert np.array_equal(sampled.states[on_knots], trajectory.states)
    assert np.all(np.isnan(sampled.controls[-1])) and not np.any(np.isnan(sampled.controls[:-1]))


# ------------------------------------------------------------------------------------- CSV, JSON
def test_csv_and_json_carry_who_the_trajectory_is_and_round_trip_the_arrays(tmp_path: Path) -> None:
    session = small_session(2, labelled=False)
    write_output(session, str(tmp_path / "out.csv"))
    write_output(session, str(tmp_path / "out.json"))
    rows = list(csv.DictReader((tmp_path / "out.csv").read_text(encoding="utf-8").splitlines()))
    first = session.trajectories[0].trajectory
    assert len(rows) == sum(t.trajectory.steps + 1 for t in session.trajectories)
    assert rows[0]["robot"] == "vacuumbot" and rows[0]["target_valence"] == "0.1"
    assert [float(r["x_px"]) for r in rows if r["trajectory"] == "0"] == first.states[:, 0].tolist()
    assert rows[first.steps]["u_x"] == ""  # no control after the last waypoint
    data = json.loads((tmp_path / "out.json").read_text(encoding="utf-8"))
    assert data["units"][1] == {"name": "x_px", "quantity": "x", "unit": "px", "kind": "state"}
    assert data["vad_version"] and data["trajectories"][1]["columns"]["theta_rad"] == (
        session.trajectories[1].trajectory.states[:, 1].tolist()
    )


# ------------------------------------------------------------------------------------ ROS 2 bags
def read_bag(path: Path) -> dict[str, object]:
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(path) as reader:
        assert sorted(p.suffix for p in path.iterdir()) == [".mcap", ".yaml"]
        return {c.topic: typestore.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()}


def seconds(duration: object) -> float:
    return duration.sec + duration.nanosec * 1e-9  # type: ignore[attr-defined]


def test_vacuumbot_bag_reads_back_as_the_sessions_arrays(tmp_path: Path) -> None:
    session = small_session(2, labelled=False)
    bag = tmp_path / "run_bag"
    write_output(session, str(bag), format="rosbag2")
    messages = read_bag(bag)
    assert sorted(messages) == [f"/vad/trajectory_00{i}/joint_trajectory" for i in range(2)]
    robot = VacuumBot()
    for i, stored in enumerate(session.trajectories):
        message = messages[f"/vad/trajectory_00{i}/joint_trajectory"]
        trajectory = stored.trajectory
        assert list(message.joint_names) == ["x", "theta", "y"]  # type: ignore[attr-defined]
        points = message.points  # type: ignore[attr-defined]
        assert len(points) == trajectory.steps + 1
        np.testing.assert_array_equal(np.array([p.positions for p in points]), trajectory.states[:, :3])
        np.testing.assert_array_equal(np.array([p.velocities for p in points]), trajectory.states[:, 3:])
        accelerations = np.array([p.accelerations for p in points])
        np.testing.assert_array_equal(accelerations[:-1], robot.interval_accelerations(trajectory))
        assert np.all(accelerations[-1] == 0.0)
        np.testing.assert_allclose([seconds(p.time_from_start) for p in points], trajectory.times, atol=1e-9)


def test_cassie_bag_holds_the_pelvis_path_and_the_footholds(tmp_path: Path) -> None:
    session = cassie_session(2)
    bag = tmp_path / "cassie_bag"
    write_output(session, str(bag), format="rosbag2", rate_hz=40.0)
    messages = read_bag(bag)
    robot = Cassie()
    for i, stored in enumerate(session.trajectories):
        trajectory = stored.trajectory
        path = messages[f"/vad/trajectory_00{i}/pelvis_path"]
        sampled = samples(robot, trajectory, rate_hz=40.0)
        poses = path.poses  # type: ignore[attr-defined]
        assert len(poses) == len(sampled.times)
        position = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in poses])
        np.testing.assert_array_equal(position, sampled.states[:, :3])
        q = poses[-1].pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))
        assert yaw == pytest.approx(math.remainder(trajectory.states[-1, 8], 2 * math.pi), abs=1e-9)
        stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in poses]
        np.testing.assert_allclose(stamps, sampled.times, atol=1e-9)
        feet = messages[f"/vad/trajectory_00{i}/footholds"].poses  # type: ignore[attr-defined]
        expected = robot.foot_positions(trajectory.states)
        np.testing.assert_array_equal([[f.position.x, f.position.y] for f in feet], expected)


def test_a_bag_replaces_a_bag_but_never_another_folder(tmp_path: Path) -> None:
    session = small_session(1, labelled=False)
    bag = tmp_path / "bag"
    write_output(session, str(bag), format="rosbag2")
    write_output(session, str(bag), format="rosbag2")  # a bag over a bag: replaced
    assert len(read_bag(bag)) == 1 and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    (tmp_path / "notes").mkdir()
    with pytest.raises(OutputError, match="not a ROS 2 bag"):
        write_output(session, str(tmp_path / "notes"), format="rosbag2")


# ---------------------------------------------------------------------------- the one export rule
def test_write_output_decides_by_suffix_and_refuses_inputs(tmp_path: Path) -> None:
    session = small_session(2, labelled=False)
    source = tmp_path / "in.h5"
    write_session(session, source)
    with pytest.raises(OutputError, match="input"):
        write_output(session, str(source), inputs=[str(source)])
    with pytest.raises(OutputError, match="input"):
        write_output(session, str(tmp_path), inputs=[str(source)], format="rosbag2")
    with pytest.raises(InvalidOptionError, match="unknown export type"):
        write_output(session, str(tmp_path / "x.txt"))
    with pytest.raises(InvalidOptionError, match="folder"):
        write_output(session, str(tmp_path / "x.gif"))  # two trajectories, one file
    with pytest.raises(InvalidOptionError, match="--rate"):
        write_output(session, str(tmp_path / "x.png"), indices=[0], rate_hz=10.0)
    written = write_output(session, str(tmp_path / "copy.h5"))
    assert written == [str(tmp_path / "copy.h5")] and (tmp_path / "copy.h5").stat().st_size > 0


def test_cassie_files_through_the_registry_one_per_trajectory(tmp_path: Path) -> None:
    session = cassie_session(2)
    written = write_output(session, str(tmp_path / "motion") + "/", format="motion-csv")
    assert [Path(p).name for p in written] == ["000_calm-0.csv", "001_calm-1.csv"]
    rows = list(csv.reader(Path(written[1]).read_text(encoding="utf-8").splitlines()))
    assert len(rows) == 21 and len(rows[0]) == session.trajectories[1].trajectory.steps + 1
    with pytest.raises(InvalidOptionError, match="unknown; use"):
        write_output(small_session(1, labelled=False), str(tmp_path / "m.csv"), format="motion-csv")
