"""Textual widgets shared by the labeller and the human evaluation: the animation, a VAD slider, help."""

from __future__ import annotations

import concurrent.futures
import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar

from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.css.scalar import Scalar
from textual.message import Message
from textual.reactive import reactive
from textual.screen import ModalScreen
from textual.strip import Strip
from textual.widget import Widget
from textual.widgets import Static

from vadcli.labeller.terminal_render import TerminalAnimation


def call_in_app(app: App[Any], callback: Callable[..., Any], *args: Any) -> None:
    """Run ``callback(*args)`` in the app's thread, from any thread (a future's done-callback runs in
    whichever thread completes it, or at once when it is already done); nothing if the app closed."""
    if not app.is_running:
        return
    if threading.get_ident() == app._thread_id:
        callback(*args)
        return
    with contextlib.suppress(RuntimeError, concurrent.futures.CancelledError):
        app.call_from_thread(callback, *args)


SPEEDS = (0.25, 0.5, 1.0, 1.5, 2.0, 4.0)
END_HOLD_S = 1.0
"""The last frame stays this long before the motion plays again."""


class AnimationView(Widget):
    """Plays a ``TerminalAnimation`` (looping, with a pause at the end), or shows a message.

    A timer ticks at ``tick_hz``; the view redraws only when the frame to show changes. ``redraws``
    counts the frames actually drawn (for measuring the redraw rate).
    """

    DEFAULT_CSS = """
    AnimationView { height: 1fr; min-height: 4; background: rgb(247,244,237); }
    """

    playing: reactive[bool] = reactive(True)

    class Resized(Message):
        def __init__(self, columns: int, rows: int) -> None:
            super().__init__()
            self.columns = columns
            self.rows = rows

    def __init__(
        self,
        *,
        tick_hz: float = 50.0,
        rows_for_width: Callable[[int], int | None] | None = None,
        id: str | None = None,
    ) -> None:
        super().__init__(id=id)
        self.rows_for_width = rows_for_width
        self.animation: TerminalAnimation | None = None
        self.message: list[str] = []
        self.position_s = 0.0
        self.speed = 1.0
        self.tick_hz = tick_hz
        self.redraws = 0
        self.first_paint_callback: Callable[[], None] | None = None
        self._frame = -1
        self._last = time.monotonic()
        self._hold_until: float | None = None

    def on_mount(self) -> None:
        self.set_interval(1.0 / self.tick_hz, self._tick)

    def on_resize(self, event: events.Resize) -> None:
        if self.rows_for_width is not None:
            rows = self.rows_for_width(event.size.width)
            if rows is not None and self.styles.max_height != Scalar.from_number(rows):
                self.styles.max_height = rows  # a wide picture needs no more rows than this
        self.post_message(self.Resized(event.size.width, event.size.height))

    # ---------------------------------------------------------------------------- control
    def show(self, animation: TerminalAnimation, *, keep_position: bool = False) -> None:
        self.animation = animation
        self.message = []
        if not keep_position:
            self.position_s = 0.0
            self.playing = True
            self._hold_until = None
        self._last = time.monotonic()
        self._frame = -1
        self.refresh()

    def show_message(self, *lines: str) -> None:
        self.animation = None
        self.message = list(lines)
        self.refresh()

    def toggle(self) -> None:
        self.playing = not self.playing
        self._last = time.monotonic()

    def replay(self) -> None:
        self.position_s = 0.0
        self._hold_until = None
        self.playing = True
        self._last = time.monotonic()

    def faster(self, step: int) -> float:
        index = min(range(len(SPEEDS)), key=lambda i: abs(SPEEDS[i] - self.speed))
        self.speed = SPEEDS[max(0, min(len(SPEEDS) - 1, index + step))]
        return self.speed

    def step(self, frames: int) -> None:
        """Pause and move ``frames`` frames (negative: back)."""
        if self.animation is None:
            return
        self.playing = False
        index = max(0, min(len(self.animation.times) - 1, self.animation.index_at(self.position_s) + frames))
        self.position_s = float(self.animation.times[index])
        self._hold_until = None
        self._tick()

    # ---------------------------------------------------------------------------- timing
    def _tick(self) -> None:
        now = time.monotonic()
        elapsed, self._last = now - self._last, now
        animation = self.animation
        if animation is None:
            return
        if self.playing:
            if self._hold_until is not None:
                if now >= self._hold_until:
                    self._hold_until = None
                    self.position_s = 0.0
            else:
                self.position_s += elapsed * self.speed
                if self.position_s >= animation.duration_s:
                    self.position_s = animation.duration_s
                    self._hold_until = now + END_HOLD_S
        frame = animation.index_at(self.position_s)
        if frame != self._frame:
            self._frame = frame
            self.refresh()

    # ---------------------------------------------------------------------------- drawing
    def render_line(self, y: int) -> Strip:
        width = self.size.width
        animation = self.animation
        background = Style(bgcolor="rgb(247,244,237)")
        if animation is None:
            top = max(0, (self.size.height - len(self.message)) // 2)
            index = y - top
            if 0 <= index < len(self.message):
                text = Text(
                    self.message[index].center(width), style=Style(color="rgb(43,45,66)", bold=index == 0)
                )
                return Strip(list(text.render(self.app.console)), width).adjust_cell_length(width, background)
            return Strip.blank(width, background)
        frame = animation.frames[min(max(self._frame, 0), len(animation.frames) - 1)]
        if y == 0:
            self.redraws += 1
            if self.first_paint_callback is not None:
                callback, self.first_paint_callback = self.first_paint_callback, None
                callback()
        if y >= len(frame):
            return Strip.blank(width, background)
        left = max(0, (width - animation.columns) // 2)
        segments: list[Segment] = [Segment(" " * left, background)] if left else []
        segments.extend(frame[y])
        return Strip(segments, left + animation.columns).adjust_cell_length(width, background)


class VadSlider(Widget, can_focus=True):
    """One VAD axis in [-1, 1] with labelled anchors; arrows move it, Home/End/0 jump, a click sets it."""

    DEFAULT_CSS = """
    VadSlider { height: 1; padding: 0 1; }
    VadSlider:focus { background: $boost; }
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("left,h", "nudge(-0.05)", "-0.05", show=False),
        Binding("right,l", "nudge(0.05)", "+0.05", show=False),
        Binding("shift+left,H,pagedown", "nudge(-0.25)", "-0.25", show=False),
        Binding("shift+right,L,pageup", "nudge(0.25)", "+0.25", show=False),
        Binding("home", "put(-1.0)", "-1", show=False),
        Binding("end", "put(1.0)", "+1", show=False),
        Binding("0", "put(0.0)", "0", show=False),
        Binding("up,k", "app.focus_previous", "up", show=False),
        Binding("down,j", "app.focus_next", "down", show=False),
    ]

    value: reactive[float] = reactive(0.0)

    class Changed(Message):
        def __init__(self, slider: VadSlider, value: float) -> None:
            super().__init__()
            self.slider = slider
            self.value = value

    def __init__(self, letter: str, low: str, high: str, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.letter = letter
        self.low = low
        self.high = high

    def validate_value(self, value: float) -> float:
        return max(-1.0, min(1.0, float(value)))

    def watch_value(self, value: float) -> None:
        self.post_message(self.Changed(self, value))

    def action_nudge(self, amount: float) -> None:
        self.value = round(round((self.value + amount) / 0.05) * 0.05, 2)

    def action_put(self, value: float) -> None:
        self.value = value

    def _track(self) -> tuple[int, int]:
        """(first column, width) of the track inside the widget's content."""
        start = 2 + 12
        width = max(5, self.size.width - start - 11 - 7)
        return start, width

    def render(self) -> Text:
        _, width = self._track()
        knob = round((self.value + 1.0) / 2.0 * (width - 1))
        centre = (width - 1) // 2
        focused = self.has_focus
        text = Text()
        text.append(f"{self.letter} ", style="bold reverse" if focused else "bold")
        text.append(f"{self.low:>11} ", style="dim")
        for column in range(width):
            if column == knob:
                text.append("●", style="bold rgb(231,111,81)")
            elif min(knob, centre) <= column <= max(knob, centre):
                text.append("━", style="rgb(42,157,143)")
            elif column == centre:
                text.append("┼", style="dim")
            else:
                text.append("─", style="dim")
        text.append(f" {self.high:<10}", style="dim")
        text.append(f" {self.value:+.2f}", style="bold")
        return text

    def on_click(self, event: events.Click) -> None:
        start, width = self._track()
        column = event.x - 1 - start  # padding of one cell
        if 0 <= column < width:
            self.value = column / (width - 1) * 2.0 - 1.0
        self.focus()


class HelpScreen(ModalScreen[None]):
    """Keys and what they do, in a box that fits the terminal (arrows and page keys scroll a long text
    on a small terminal); any other key, or a click, closes it."""

    DEFAULT_CSS = """
    HelpScreen { align: center middle; }
    HelpScreen > VerticalScroll { width: auto; max-width: 100%; height: auto; max-height: 100%;
                                  padding: 0 1; background: $panel; }
    HelpScreen > VerticalScroll > Static { width: auto; max-width: 104; padding: 1 1; }
    """
    SCROLL_KEYS = ("up", "down", "pageup", "pagedown", "home", "end")

    def __init__(self, text: str) -> None:
        super().__init__()
        self.text = text

    def compose(self) -> ComposeResult:
        with VerticalScroll():
            yield Static(self.text)

    def on_key(self, event: events.Key) -> None:
        event.stop()
        box = self.query_one(VerticalScroll)
        actions = {
            "up": box.scroll_up,
            "down": box.scroll_down,
            "pageup": box.scroll_page_up,
            "pagedown": box.scroll_page_down,
            "home": box.scroll_home,
            "end": box.scroll_end,
        }
        if event.key in actions:
            actions[event.key](animate=False)
            return
        self.dismiss()

    def on_click(self) -> None:
        self.dismiss()


def playback_text(view: AnimationView, width: int) -> Text:
    """``▶ 1.2 / 4.0 s ━━━━╸──── ×1.0`` for the view's current state."""
    animation = view.animation
    text = Text()
    if animation is None:
        return text
    text.append("▶ playing " if view.playing else "‖ paused  ", style="bold")
    text.append(f"{view.position_s:4.1f} / {animation.duration_s:4.1f} s  ")
    bar = max(5, min(40, width - 40))
    filled = round(view.position_s / max(animation.duration_s, 1e-9) * bar)
    text.append("━" * filled, style="rgb(42,157,143)")
    text.append("─" * (bar - filled), style="dim")
    text.append(f"  ×{view.speed:g}", style="bold")
    text.append("   space pause · r replay · +/- speed · ,/. step", style="dim")
    return text


def playback_bindings(*, show_replay: bool) -> list[BindingType]:
    """The keys both full-screen apps share, after their own: playback control, help and quit."""
    return [
        Binding("space", "toggle_play", "pause", show=False),
        Binding("r", "replay", "replay", show=show_replay),
        Binding("plus,equals_sign", "speed(1)", "faster", show=False),
        Binding("minus", "speed(-1)", "slower", show=False),
        Binding("comma", "step(-1)", "frame back", show=False),
        Binding("full_stop", "step(1)", "frame forward", show=False),
        Binding("question_mark", "help", "help"),
        Binding("q", "quit", "quit"),
        Binding("ctrl+c", "quit", "quit", show=False, priority=True),
    ]
