"""Motion files for any robot: MP4 video (imageio-ffmpeg's bundled ffmpeg), GIF and PNG frame strips.

Robots whose registry entry names a renderer (VacuumBot, Cassie) use its Pillow drawings with a
caption band; other robots fall back to the labeller's drawings (``terminal_render.drawer_for``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from vadcli.errors import InvalidOptionError, OutputError, PreconditionError
from vadcli.labeller.terminal_render import animation_times, drawer_for
from vadcli.render.common import save_image
from vadcli.types import Trajectory

VIDEO_SIZE = (640, 208)
"""Frame size of MP4 exports (both sides multiples of 16, as H.264 encoders prefer)."""
VIDEO_FPS = 25.0
MOTION_SUFFIXES = (".gif", ".png", ".mp4")


def _own_renderer(robot: str) -> object | None:
    """The robot's Pillow renderer module (its registry entry's), or None."""
    from vadcli.registry import entry_for

    return entry_for(robot).renderer_module()


def motion_frames(
    trajectory: Trajectory,
    *,
    fps: float = VIDEO_FPS,
    size: tuple[int, int] = VIDEO_SIZE,
    caption: str | None = None,
) -> list[Image.Image]:
    """RGB frames of the motion in real time at ``fps`` (the last one at the final time)."""
    renderer = _own_renderer(trajectory.task.robot)
    frames_function = getattr(renderer, "frames", None) if renderer is not None else None
    if callable(frames_function):
        return [image.convert("RGB") for image in frames_function(trajectory, fps, size, caption=caption)]
    drawer = drawer_for(trajectory.task.robot)
    images = [drawer(trajectory, float(t), size) for t in animation_times(trajectory.duration_s, fps)]
    if caption:
        for image in images:
            ImageDraw.Draw(image).text((6, 4), caption, fill=(43, 45, 66))
    return images


def write_mp4(
    trajectory: Trajectory,
    path: str | Path,
    *,
    fps: float = VIDEO_FPS,
    size: tuple[int, int] = VIDEO_SIZE,
    caption: str | None = None,
    hold_s: float = 1.0,
) -> Path:
    """An H.264 MP4 of the motion in real time; the last frame is held ``hold_s`` seconds."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise PreconditionError(
            "MP4 export needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
            "GIF and PNG work without it"
        ) from None
    width, height = int(size[0]), int(size[1])
    if width % 2 or height % 2:
        raise InvalidOptionError(f"video frames need even sides, got {width} x {height}")
    target = Path(path)
    if not target.parent.exists():
        raise OutputError(f"{target}: folder {target.parent} does not exist")
    images = motion_frames(trajectory, fps=fps, size=(width, height), caption=caption)
    images += [images[-1]] * max(0, round(hold_s * fps))
    temp = target.with_name(f".{target.name}.writing.mp4")
    writer = imageio_ffmpeg.write_frames(
        str(temp), (width, height), fps=fps, quality=7, macro_block_size=2, ffmpeg_log_level="error"
    )
    try:
        writer.send(None)
        for image in images:
            writer.send(np.ascontiguousarray(np.asarray(image, dtype=np.uint8)))
        writer.close()
        temp.replace(target)
    except (OSError, RuntimeError) as error:
        raise OutputError(f"{target}: cannot write the video ({error})") from None
    finally:
        if temp.exists():
            temp.unlink()
    return target


def write_motion(trajectory: Trajectory, path: str | Path, *, caption: str | None = None) -> Path:
    """Write ``path`` by its suffix: ``.gif`` animation, ``.png`` frame strip or ``.mp4`` video."""
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in MOTION_SUFFIXES:
        raise InvalidOptionError(f"{target}: choose a .gif, .png or .mp4 output")
    if suffix == ".mp4":
        return write_mp4(trajectory, target, caption=caption)
    renderer = _own_renderer(trajectory.task.robot)
    name = "write_gif" if suffix == ".gif" else "write_strip"
    function = getattr(renderer, name, None) if renderer is not None else None
    try:
        if callable(function):
            function(trajectory, target, caption=caption)
            return target
        if suffix == ".gif":
            return write_gif(trajectory, target, caption=caption)
        return write_strip(trajectory, target, caption=caption)
    except OSError as error:
        raise OutputError(f"{target}: cannot write ({error.strerror or error})") from None


def write_gif(trajectory: Trajectory, path: str | Path, *, caption: str | None = None) -> Path:
    """An animated GIF drawn by the generic drawer of the robot (``terminal_render.drawer_for``)."""
    target = Path(path)
    fps = 20.0
    images = motion_frames(trajectory, fps=fps, size=(480, 160), caption=caption)
    durations = [round(1000 / fps)] * len(images)
    durations[-1] = 1000
    return save_image(
        images[0], target, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
    )


def write_strip(
    trajectory: Trajectory, path: str | Path, *, caption: str | None = None, count: int = 6
) -> Path:
    """A PNG strip of ``count`` frames drawn by the generic drawer of the robot."""
    target = Path(path)
    drawer = drawer_for(trajectory.task.robot)
    size = (480, 160)
    times = np.linspace(0.0, trajectory.duration_s, count)
    header = 20 if caption else 0
    strip = Image.new("RGB", (size[0], header + count * (size[1] + 4) - 4), (255, 255, 255))
    if caption:
        ImageDraw.Draw(strip).text((6, 4), caption, fill=(43, 45, 66))
    for index, t in enumerate(times):
        strip.paste(drawer(trajectory, float(t), size), (0, header + index * (size[1] + 4)))
    return save_image(strip, target, format="PNG")
