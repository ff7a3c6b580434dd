"""Pictures and files for people and tools, by robot: GIF animations, PNG strips, CSV waypoints."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from vadcli.atomic import replacing
from vadcli.types import FloatArray, Trajectory

if TYPE_CHECKING:
    from vadcli.session.model import Session


def write_gif_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's animated GIF of ``trajectory``."""
    _renderer(robot, "write_gif")(trajectory, path, caption=caption)


def write_strip_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's PNG strip of frames of ``trajectory``."""
    _renderer(robot, "write_strip")(trajectory, path, caption=caption)


def _renderer(robot: str, name: str) -> Callable[..., object]:
    """The function ``name`` of the robot's renderer; robots without one are drawn by the generic
    channel plots of ``vadcli.labeller.video``."""
    from vadcli.registry import entry_for

    module = entry_for(robot).renderer_module()
    if module is None:
        from vadcli.labeller import video

        generic: Callable[..., object] = video.write_gif if name == "write_gif" else video.write_strip
        return generic
    function: Callable[..., object] = getattr(module, name)
    return function


def write_waypoints_csv(
    state_names: list[str], control_names: list[str], trajectory: Trajectory, path: Path
) -> None:
    """Columns: time_s, every state, then the control held from this waypoint on (empty on the last)."""
    with replacing(path) as temporary, temporary.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", *state_names, *control_names])
        times = trajectory.times
        for k in range(trajectory.steps + 1):
            if k < trajectory.steps:
                controls = [f"{v:.6f}" for v in trajectory.controls[k]]
            else:
                controls = [""] * len(control_names)
            writer.writerow([f"{times[k]:.6f}", *(f"{v:.6f}" for v in trajectory.states[k]), *controls])


def write_json(payload: Mapping[str, object], path: Path, *, create_folder: bool = False) -> None:
    """``payload`` as indented JSON (numpy numbers as floats), replacing ``path`` atomically."""
    with replacing(path, create_folder=create_folder) as temporary:
        temporary.write_text(json.dumps(payload, indent=2, default=float) + "\n", encoding="utf-8")


# =============================================================================== one export rule
# Every command that writes a session's trajectories calls ``write_output``: the output's format comes
# from ``--format`` or the suffix, and a folder output (``DIR/``) holds one file per trajectory.
SUFFIX_FORMATS = {
    ".h5": "session",
    ".hdf5": "session",
    ".csv": "csv",
    ".json": "json",
    ".gif": "gif",
    ".png": "png",
    ".mp4": "mp4",
}
MOTION_FORMATS = ("gif", "png", "mp4")
BUILT_IN_FORMATS = ("session", "csv", "json", *MOTION_FORMATS, "rosbag2")
STDOUT = "-"


def output_format(output: str, format: str | None, robot: str | None = None) -> str:
    """The format ``output`` is written in: ``format`` if given (a built-in one or one of the robot's
    ``exporters``), else by suffix; ``-`` alone is a session on stdout."""
    from vadcli.errors import InvalidOptionError

    own: tuple[str, ...] = ()
    if robot is not None:
        from vadcli.registry import entry_for

        own = tuple(sorted(entry_for(robot).exporters))
    if format is not None:
        name = "rosbag2" if format == "rosbag" else format
        if name in BUILT_IN_FORMATS or name in own:
            return name
        raise InvalidOptionError(f"--format {format!r}: unknown; use {', '.join((*BUILT_IN_FORMATS, *own))}")
    if output == STDOUT:
        return "session"
    suffix = Path(output).suffix.lower()
    if suffix in SUFFIX_FORMATS:
        return SUFFIX_FORMATS[suffix]
    raise InvalidOptionError(
        f"{output}: unknown export type; use .h5, .csv, .json, .gif, .png or .mp4, "
        "or --format (rosbag2 for a ROS 2 bag folder)"
    )


def is_folder_output(output: str) -> bool:
    """``DIR/`` or an existing folder: one file per trajectory goes into it."""
    return output.endswith(("/", "\\")) or (output != STDOUT and Path(output).is_dir())


def target_file_name(index: int, target_name: str, suffix: str) -> str:
    """``003_joy.gif``: the trajectory's index and its target's name, sanitised for any file system."""
    import re

    slug = re.sub(r"[^a-z0-9]+", "-", target_name.lower()).strip("-")[:40] or "trajectory"
    return f"{index:03d}_{slug}{suffix}"


def write_output(
    session: Session,
    output: str,
    *,
    inputs: Sequence[str] = (),
    format: str | None = None,
    indices: Sequence[int] | None = None,
    rate_hz: float | None = None,
    caption: str | None = None,
    summary: Mapping[str, object] | None = None,
    session_writer: Callable[[Session, str], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[str]:
    """Write ``session`` (its trajectories ``indices``, all by default) to ``output``; the paths written.

    * ``session`` (``.h5``, ``.hdf5``, ``-``): the session file, by ``session_writer`` (the CLI's, which
      records the command line) or ``vadcli.session.io.write_session``;
    * ``csv`` / ``json``: every trajectory with unit-carrying columns (``-`` writes them to stdout);
      ``rate_hz`` resamples with the robot's interpolation;
    * ``rosbag2``: one ROS 2 bag folder (MCAP storage), one namespace of topics per trajectory;
    * ``gif`` / ``png`` / ``mp4`` and the robot's own ``exporters``: one trajectory to a file, or one
      file per trajectory into a folder (``DIR/``, names ``target_file_name``).

    Nothing is written over an input; every file is replaced atomically. ``progress`` is called with
    the number of trajectories done after each per-trajectory file.
    """
    from vadcli.errors import InvalidOptionError

    kind = output_format(output, format, session.robot)
    chosen = _chosen(session, indices)
    if rate_hz is not None and kind not in ("csv", "json", "rosbag2"):
        raise InvalidOptionError(f"--rate resamples csv, json and rosbag2 exports, not {kind}")
    if kind == "session":
        if is_folder_output(output):
            raise InvalidOptionError(f"{output}: a session is one file, not a folder")
        if session_writer is not None:
            session_writer(session, output)
        else:
            from vadcli.session.io import write_session

            write_session(session, output, inputs=inputs)
        return [output]
    if output == STDOUT:
        if kind not in ("csv", "json"):
            raise InvalidOptionError(f"-o - writes a session, csv or json to stdout, not {kind}")
        import sys

        text = (
            _csv_text(session, chosen, rate_hz)
            if kind == "csv"
            else _json_text(session, chosen, rate_hz, summary)
        )
        sys.stdout.write(text)
        return [output]
    if kind in ("csv", "json", "rosbag2"):
        target = Path(output.rstrip("/\\") if kind == "rosbag2" else output)
        _refuse_inputs([target], inputs)
        if kind == "rosbag2":
            write_rosbag(session, target, chosen, rate_hz)
        else:
            text = (
                _csv_text(session, chosen, rate_hz)
                if kind == "csv"
                else _json_text(session, chosen, rate_hz, summary)
            )
            with replacing(target) as temporary:
                temporary.write_text(text, encoding="utf-8")
        return [str(target)]
    write_one = _per_trajectory_writer(session, kind, caption)
    if is_folder_output(output):
        folder = Path(output)
        folder.mkdir(parents=True, exist_ok=True)
        suffix = f".{kind}" if kind in MOTION_FORMATS else ".csv"
        targets = [folder / target_file_name(i, _target_name(session, i), suffix) for i in chosen]
    elif len(chosen) == 1:
        targets = [Path(output)]
    else:
        raise InvalidOptionError(
            f"{output}: {len(chosen)} trajectories need a folder (-o DIR/) or one --index for {kind}"
        )
    _refuse_inputs(targets, inputs)
    for done, (index, target) in enumerate(zip(chosen, targets, strict=True), start=1):
        write_one(index, target)
        if progress is not None:
            progress(done)
    return [str(t) for t in targets]


def _chosen(session: Session, indices: Sequence[int] | None) -> list[int]:
    from vadcli.errors import InvalidOptionError

    count = len(session.trajectories)
    if count == 0:
        raise InvalidOptionError("the session holds no trajectories to export")
    chosen = list(range(count)) if indices is None else list(indices)
    for index in chosen:
        if not 0 <= index < count:
            raise InvalidOptionError(
                f"--index {index} is out of range: the session holds {count} trajectories"
            )
    return chosen


def _refuse_inputs(targets: Sequence[Path], inputs: Sequence[str]) -> None:
    """An OutputError when a target is an input, or a folder that holds one."""
    from vadcli.errors import OutputError

    sources = [Path(s).resolve() for s in inputs if s != STDOUT and Path(s).exists()]
    for target in targets:
        resolved = target.resolve()
        for source in sources:
            if source == resolved or resolved in source.parents:
                raise OutputError(
                    f"{target}: refusing to overwrite an input file; choose another output path"
                )


def _target_name(session: Session, index: int) -> str:
    stored = session.trajectories[index]
    target = stored.trajectory.target
    return stored.target_name or (str(target) if target is not None else "")


def _per_trajectory_writer(session: Session, kind: str, caption: str | None) -> Callable[[int, Path], None]:
    if kind in MOTION_FORMATS:
        from vadcli.labeller.video import write_motion

        def write_picture(index: int, target: Path) -> None:
            name = caption if caption is not None else (_target_name(session, index) or None)
            write_motion(session.trajectories[index].trajectory, target.with_suffix(f".{kind}"), caption=name)

        return write_picture
    from vadcli.registry import entry_for

    exporter = entry_for(session.robot).exporter(kind)

    def write_robot_file(index: int, target: Path) -> None:
        exporter(session.trajectories[index].trajectory, target)

    return write_robot_file


# ------------------------------------------------------------------------------ columns, samples
@dataclass(frozen=True)
class Column:
    """One exported quantity: ``name`` carries the unit (``x_px``, ``dtheta_rad_s``, ``u_x``)."""

    name: str
    quantity: str
    """The robot's state or control name (``x``, ``u_x``), or ``time``."""
    unit: str
    """``px``, ``rad/s``, ``m/s^2``; ``1`` for a dimensionless quantity (no suffix on the name)."""
    kind: str
    """``time``, ``state`` or ``control`` (the control held from this sample on)."""


def column_name(quantity: str, unit: str) -> str:
    """``x`` in ``px/s^2`` -> ``x_px_s2``; a dimensionless (``1``) or unknown unit adds nothing."""
    if unit in ("", "1"):
        return quantity
    return f"{quantity}_{unit.replace('^', '').replace('/', '_')}"


def columns(robot: object, spec: Mapping[str, object]) -> list[Column]:
    """The time column, then one column per state and per control, with the robot's units."""
    from robots.base import HasUnits

    state_names = [str(n) for n in spec["state_names"]]  # type: ignore[attr-defined]
    control_names = [str(n) for n in spec["control_names"]]  # type: ignore[attr-defined]
    if isinstance(robot, HasUnits):
        state_units, control_units = list(robot.state_units), list(robot.control_units)
    else:
        state_units, control_units = [""] * len(state_names), [""] * len(control_names)
    return [
        Column("time_s", "time", "s", "time"),
        *(Column(column_name(n, u), n, u, "state") for n, u in zip(state_names, state_units, strict=True)),
        *(
            Column(column_name(n, u), n, u, "control")
            for n, u in zip(control_names, control_units, strict=True)
        ),
    ]


@dataclass(frozen=True)
class Samples:
    """A trajectory at sample times: the waypoints themselves, or a resampling at a rate.

    times (N,), states (N, S); controls (N, U), the control held from each sample on (NaN at the end);
    accelerations (N, P) of the robot's position rows (zero at the end), or None when the robot does
    not say how it moves between waypoints.
    """

    times: FloatArray
    states: FloatArray
    controls: FloatArray
    accelerations: FloatArray | None


KNOT_SNAP_S = 1e-9
"""Resampling: grid times this close to a waypoint's time are taken as that time."""


def samples(robot: object, trajectory: Trajectory, rate_hz: float | None = None) -> Samples:
    """The waypoints (``rate_hz`` None) or samples every 1 / ``rate_hz`` s plus the final time, moving
    between waypoints as the robot's dynamics do (``robots.base.Interpolating``)."""
    import numpy as np

    from robots.base import Interpolating, sample_constant_acceleration
    from vadcli.errors import InvalidOptionError

    knots = trajectory.times
    if rate_hz is None:
        times = knots
    else:
        if not (rate_hz > 0 and np.isfinite(rate_hz)):
            raise InvalidOptionError(
                f"--rate must be a positive number of samples per second, got {rate_hz:g}"
            )
        if not isinstance(robot, Interpolating):
            name = getattr(getattr(robot, "spec", None), "name", "this robot")
            raise InvalidOptionError(f"--rate: robot {name} does not say how it moves between waypoints")
        count = int(np.floor(trajectory.duration_s * rate_hz + 1e-9)) + 1
        grid = np.arange(count) / rate_hz
        grid = np.append(grid[grid < knots[-1] - KNOT_SNAP_S], knots[-1])
        # A grid time within a nanosecond of a waypoint is that waypoint's time (0.6 = 3 x 0.2 s is
        # 0.6000000000000001 as a sum of time steps): there the sample is the waypoint, bit for bit.
        nearest = np.clip(np.searchsorted(knots, grid), 1, len(knots) - 1)
        closer = np.where(grid - knots[nearest - 1] < knots[nearest] - grid, nearest - 1, nearest)
        times = np.where(np.abs(knots[closer] - grid) < KNOT_SNAP_S, knots[closer], grid)
    interval = np.clip(np.searchsorted(knots, times, side="right") - 1, 0, trajectory.steps - 1)
    controls = trajectory.controls[interval].copy()
    controls[times >= knots[-1]] = np.nan
    if not isinstance(robot, Interpolating):
        return Samples(times, trajectory.states.copy(), controls, None)
    states, accelerations = sample_constant_acceleration(
        trajectory, robot.position_rows, robot.velocity_rows, robot.interval_accelerations(trajectory), times
    )
    return Samples(times, states, controls, accelerations)


def _described(session: Session, index: int) -> dict[str, object]:
    """Who a trajectory is: index, target VAD and name, origin, uid and the model's hash."""
    from vadcli import __version__

    stored = session.trajectories[index]
    target = stored.trajectory.target
    model_hash = stored.model_hash or (session.model.sha256 if session.model is not None else "")
    return {
        "trajectory": index,
        "robot": session.robot,
        "target_name": stored.target_name,
        "target_valence": None if target is None else target.valence,
        "target_arousal": None if target is None else target.arousal,
        "target_dominance": None if target is None else target.dominance,
        "model_hash": model_hash,
        "origin": stored.origin,
        "uid": stored.uid,
        "vad_version": __version__,
    }


CSV_LEADING = (
    "trajectory",
    "robot",
    "target_name",
    "target_valence",
    "target_arousal",
    "target_dominance",
    "model_hash",
    "vad_version",
)
"""The CSV's first columns, repeated on every row of a trajectory (one tidy table for all of them)."""


def _csv_text(session: Session, chosen: Sequence[int], rate_hz: float | None) -> str:
    import io

    from vadcli.registry import entry_for

    robot = entry_for(session.robot).load()
    table = columns(robot, session.robot_spec)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([*CSV_LEADING, *(c.name for c in table)])
    for index in chosen:
        about = _described(session, index)
        leading = ["" if about[key] is None else about[key] for key in CSV_LEADING]
        sampled = samples(robot, session.trajectories[index].trajectory, rate_hz)
        for k, time_s in enumerate(sampled.times):
            values = [*sampled.states[k], *sampled.controls[k]]
            writer.writerow(
                [*leading, repr(float(time_s)), *("" if v != v else repr(float(v)) for v in values)]
            )
    return buffer.getvalue()


def _json_text(
    session: Session, chosen: Sequence[int], rate_hz: float | None, summary: Mapping[str, object] | None
) -> str:
    from vadcli import __version__
    from vadcli.registry import entry_for

    robot = entry_for(session.robot).load()
    table = columns(robot, session.robot_spec)
    items = []
    for index in chosen:
        sampled = samples(robot, session.trajectories[index].trajectory, rate_hz)
        values = [sampled.times[:, None], sampled.states, sampled.controls]
        import numpy as np

        matrix = np.concatenate(values, axis=1)
        arrays = {c.name: [None if v != v else float(v) for v in matrix[:, j]] for j, c in enumerate(table)}
        items.append(_described(session, index) | {"samples": len(sampled.times), "columns": arrays})
    payload: dict[str, object] = {
        "vad_version": __version__,
        "robot": session.robot,
        "rate_hz": rate_hz,
        "interpolation": "constant acceleration within each interval; controls held (zero-order hold)",
        "units": [{"name": c.name, "quantity": c.quantity, "unit": c.unit, "kind": c.kind} for c in table],
        "trajectories": items,
    }
    if summary is not None:
        payload["summary"] = dict(summary)
    return json.dumps(payload, indent=2, default=float) + "\n"


# ------------------------------------------------------------------------------------ ROS 2 bags
BAG_FRAME = "world"
"""``header.frame_id`` of every message: the task's world frame (VacuumBot: px, Cassie: m)."""


def bag_namespace(index: int) -> str:
    """The topics of trajectory ``index`` live under ``/vad/trajectory_003``."""
    return f"/vad/trajectory_{index:03d}"


def write_rosbag(session: Session, target: Path, chosen: Sequence[int], rate_hz: float | None = None) -> Path:
    """One rosbag2 folder (MCAP storage, bag format 9) at ``target``: for every trajectory the messages
    of its robot's ``rosbag_layout`` under ``bag_namespace(index)``, each written once at time 0 + index ns.

    Written into a hidden folder beside ``target`` and renamed into place; an existing bag at ``target``
    is replaced only after the new one is complete."""
    import os
    import shutil
    import tempfile

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from vadcli.errors import OutputError
    from vadcli.registry import entry_for, resolve

    entry = entry_for(session.robot)
    robot = entry.load()
    layout = resolve(entry.rosbag_layout)
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.exists():
        raise OutputError(f"{target}: folder {folder} does not exist")
    if target.exists() and not (target / "metadata.yaml").exists():
        raise OutputError(f"{target}: exists and is not a ROS 2 bag; choose another output path")
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder))
    try:
        bag = staging / target.name
        with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            for index in chosen:
                trajectory = session.trajectories[index].trajectory
                sampled = samples(robot, trajectory, rate_hz)
                for topic, msgtype, message in layout(robot, trajectory, sampled, typestore):
                    connection = writer.add_connection(
                        f"{bag_namespace(index)}/{topic}", msgtype, typestore=typestore
                    )
                    writer.write(connection, index, typestore.serialize_cdr(message, msgtype))
        old = staging / ".replaced"
        if target.exists():
            os.replace(target, old)
        os.replace(bag, target)
    except OSError as error:
        raise OutputError(
            f"{target}: cannot write ({error.strerror or error}); nothing was changed"
        ) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return target


def _duration(typestore: object, seconds: float) -> object:
    nanoseconds = round(seconds * 1e9)
    return typestore.types["builtin_interfaces/msg/Duration"](  # type: ignore[attr-defined]
        sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000
    )


def _header(typestore: object, seconds: float = 0.0) -> object:
    nanoseconds = round(seconds * 1e9)
    types = typestore.types  # type: ignore[attr-defined]
    stamp = types["builtin_interfaces/msg/Time"](
        sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000
    )
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=BAG_FRAME)


def joint_trajectory_messages(
    robot: object, trajectory: Trajectory, sampled: Samples, typestore: object
) -> list[tuple[str, str, object]]:
    """``joint_trajectory`` (``trajectory_msgs/msg/JointTrajectory``): one joint per position row of the
    robot (VacuumBot: x px, theta rad, y px), one point per sample with positions, velocities,
    accelerations (the interval's constant one; 0 at the end) and time_from_start."""
    import numpy as np

    from robots.base import Interpolating
    from vadcli.errors import InvalidOptionError

    if not isinstance(robot, Interpolating) or sampled.accelerations is None:
        raise InvalidOptionError("rosbag2: the robot does not name its position and velocity rows")
    types = typestore.types  # type: ignore[attr-defined]
    names = [str(robot.spec.state_names[row]) for row in robot.position_rows]  # type: ignore[attr-defined]
    positions, velocities = list(robot.position_rows), list(robot.velocity_rows)
    points = [
        types["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array(sampled.states[k, positions], dtype=np.float64),
            velocities=np.array(sampled.states[k, velocities], dtype=np.float64),
            accelerations=np.array(sampled.accelerations[k], dtype=np.float64),
            effort=np.zeros(0, dtype=np.float64),
            time_from_start=_duration(typestore, float(t)),
        )
        for k, t in enumerate(sampled.times)
    ]
    msgtype = "trajectory_msgs/msg/JointTrajectory"
    message = types[msgtype](header=_header(typestore), joint_names=names, points=points)
    return [("joint_trajectory", msgtype, message)]


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    import math

    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def pelvis_path_messages(
    robot: object, trajectory: Trajectory, sampled: Samples, typestore: object
) -> list[tuple[str, str, object]]:
    """``pelvis_path`` (``nav_msgs/msg/Path``): one pose per sample, stamped with its time from the
    start, position (x, y, z) m and orientation from (roll, pitch, yaw) rad; ``footholds``
    (``geometry_msgs/msg/PoseArray``): the stance foot of each phase on the floor (z = 0), in order
    (foot j lands at waypoint 6 j), from the robot's ``foot_positions`` of the stored waypoints."""
    types = typestore.types  # type: ignore[attr-defined]
    names = list(robot.spec.state_names)  # type: ignore[attr-defined]
    x, y, z = (names.index(n) for n in ("x", "y", "z"))
    roll, pitch, yaw = (names.index(n) for n in ("roll", "pitch", "yaw"))
    point, orientation = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
    poses = []
    for k, time_s in enumerate(sampled.times):
        state = sampled.states[k]
        qx, qy, qz, qw = quaternion(float(state[roll]), float(state[pitch]), float(state[yaw]))
        pose = types["geometry_msgs/msg/Pose"](
            position=point(x=float(state[x]), y=float(state[y]), z=float(state[z])),
            orientation=orientation(x=qx, y=qy, z=qz, w=qw),
        )
        poses.append(
            types["geometry_msgs/msg/PoseStamped"](header=_header(typestore, float(time_s)), pose=pose)
        )
    feet = robot.foot_positions(trajectory.states)  # type: ignore[attr-defined]
    footholds = [
        types["geometry_msgs/msg/Pose"](
            position=point(x=float(fx), y=float(fy), z=0.0),
            orientation=orientation(x=0.0, y=0.0, z=0.0, w=1.0),
        )
        for fx, fy in feet
    ]
    return [
        (
            "pelvis_path",
            "nav_msgs/msg/Path",
            types["nav_msgs/msg/Path"](header=_header(typestore), poses=poses),
        ),
        (
            "footholds",
            "geometry_msgs/msg/PoseArray",
            types["geometry_msgs/msg/PoseArray"](header=_header(typestore), poses=footholds),
        ),
    ]
