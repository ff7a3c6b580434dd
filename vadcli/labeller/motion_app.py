"""The frame both full-screen apps share, the labeller (``app``) and the human evaluation (``eval_app``):
a title bar, the motion, its playback line, the app's own question and answer widgets, a status line
and the footer of keys; and what the playback keys, help and quit do.

An app gives its own ``CSS`` (``FRAME_CSS`` first) and ``BINDINGS`` (``playback_bindings`` last, so
the footer lists the app's own keys first), the widgets between the playback line and the status line
(``_compose_answer``), its help text, and its title bar (``_update_bars``, which hands the title to
``_show_bars``).
"""

from __future__ import annotations

import time

from rich.text import Text
from textual.app import App, ComposeResult
from textual.widgets import Footer, Static

from vadcli.console import printable
from vadcli.labeller.widgets import AnimationView, HelpScreen, playback_text

FRAME_CSS = """
Screen { layout: vertical; }
#title { height: 1; background: $primary-background; padding: 0 1; }
#playback { height: 1; padding: 0 1; }
#status { padding: 0 1; }
"""
"""The style of the frame's own widgets: an app's ``CSS`` is this, then the style of its own widgets."""


class MotionApp(App[None]):
    """A textual app that shows one motion at a time above the app's question (see the module)."""

    def __init__(self) -> None:
        super().__init__()
        self.started = time.monotonic()
        self._bars = ("", "")

    # ------------------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield Static(id="title")
        yield AnimationView(id="animation", rows_for_width=self._rows_for_width)
        yield Static(id="playback")
        yield from self._compose_answer()
        yield Static(id="status")
        yield Footer()

    def _compose_answer(self) -> ComposeResult:
        """The app's widgets between the playback line and the status line."""
        raise NotImplementedError

    def _rows_for_width(self, columns: int) -> int | None:
        """How many rows the motion needs at ``columns`` wide (None: all there are)."""
        return None

    def _help_text(self) -> str:
        raise NotImplementedError

    @property
    def view(self) -> AnimationView:
        return self.query_one(AnimationView)

    def _cells(self) -> tuple[int, int]:
        """(columns, rows) to draw the motion at: the view's size, at least 16 x 4."""
        size = self.view.size
        return max(16, size.width), max(4, size.height)

    # ------------------------------------------------------------------------------ bars
    def _update_bars(self) -> None:
        """Build the title bar and hand it to ``_show_bars``; called 10 times a second."""
        raise NotImplementedError

    def _elapsed(self) -> str:
        """``mm:ss`` since the app started."""
        minutes, seconds = divmod(int(time.monotonic() - self.started), 60)
        return f"{minutes:02d}:{seconds:02d}"

    def _show_bars(self, title: Text) -> None:
        """Show ``title`` and the playback line, redrawing only what changed."""
        playback = playback_text(self.view, self.size.width)
        if (title.plain, playback.plain) != self._bars:
            self._bars = (title.plain, playback.plain)
            self.query_one("#title", Static).update(title)
            self.query_one("#playback", Static).update(playback)

    def _status(self, message: str, *, error: bool = False) -> None:
        # Messages quote file names, labeller names and typed text: never raw control characters.
        shown = "\n".join(printable(line, limit=500) for line in message.splitlines())
        self.query_one("#status", Static).update(Text(shown, style="bold red" if error else ""))

    # ------------------------------------------------------------------------------ playback
    def _playback_changed(self) -> None:
        """After a pause, speed or step key; by default the playback line follows at the next tick."""

    def action_toggle_play(self) -> None:
        self.view.toggle()
        self._playback_changed()

    def action_replay(self) -> None:
        self.view.replay()

    def action_speed(self, step: int) -> None:
        self.view.faster(step)
        self._playback_changed()

    def action_step(self, frames: int) -> None:
        self.view.step(frames)
        self._playback_changed()

    def action_help(self) -> None:
        self.push_screen(HelpScreen(self._help_text()))

    async def action_quit(self) -> None:
        self.exit()
