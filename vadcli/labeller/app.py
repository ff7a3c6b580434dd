"""The full-screen labeller (textual): watch each motion, answer with three sliders or with words.

Every accepted label goes through the ``LabelQueue`` to the ``LabelStore``, which rewrites the output
file at once; quitting at any moment (q, Ctrl-C, a closed terminal) loses nothing. The next query's
animation is prepared in a background thread while the person answers the current one.
"""

from __future__ import annotations

import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import ClassVar

from rich.text import Text
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.widgets import Input, Static

from vadcli.console import printable
from vadcli.errors import VadError
from vadcli.labeller.language import TextToVad
from vadcli.labeller.motion_app import FRAME_CSS, MotionApp
from vadcli.labeller.plain import try_numbers
from vadcli.labeller.store import LabelQueue, make_label
from vadcli.labeller.terminal_render import (
    AnimationPreparer,
    TerminalAnimation,
    picture_description,
    preferred_rows,
)
from vadcli.labeller.widgets import AnimationView, VadSlider, call_in_app, playback_bindings
from vadcli.session.model import StoredTrajectory
from vadcli.types import VAD

ANCHORS = (
    ("V", "valence", "unpleasant", "pleasant"),
    ("A", "arousal", "calm", "excited"),
    ("D", "dominance", "submissive", "dominant"),
)

LABEL_HELP = """[b]vad label[/b] — how does the robot's motion feel?

[b]Motion[/b]   space pause / play · r replay · + / - speed · , / . one frame back / on
[b]Sliders[/b]  ↑ ↓ (or Tab) choose V, A or D · ← → move by 0.05 · Shift+← → or PgUp / PgDn by 0.25
         Home / End / 0 jump to -1 / +1 / 0 · a click on a slider sets it
         V unpleasant … pleasant · A calm … excited · D submissive … dominant
[b]Words[/b]    / types a word or a sentence; Enter shows its VAD on the sliders,
         Enter again accepts it (move the sliders first to adjust it);
         three numbers such as 0.5 -0.2 0.8 are accepted as they are · Esc leaves the box
[b]Answer[/b]   Enter accept · s skip · b back · n next query without a label
         u undo the last label · ? this help · q or Ctrl-C quit

Every accepted label is saved at once; run the same command again to resume.
Press any key to close this help."""


@dataclass
class Mapping:
    text: str
    vad: VAD
    backend: str


class LabellerApp(MotionApp):
    """Label the queries of a ``LabelQueue``; see ``LABEL_HELP`` for the keys."""

    TITLE = "vad label"
    CSS = (
        FRAME_CSS
        + """
    #title { color: $text; }
    #question { height: 1; padding: 0 1; color: $text-muted; }
    #words { margin: 0 1; }
    #status { height: 2; }
    """
    )

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("enter", "accept", "accept"),
        Binding("s", "skip", "skip"),
        Binding("b", "go_back", "back"),
        Binding("u", "undo", "undo"),
        Binding("n", "next_unlabelled", "next unlabelled", show=False),
        Binding("slash", "focus_words", "words"),
        Binding("escape", "focus_sliders", "sliders", show=False),
        *playback_bindings(show_replay=False),
    ]

    def __init__(
        self,
        queue: LabelQueue,
        *,
        robot: str,
        text_to_vad: TextToVad,
        input_name: str = "",
        preparer: AnimationPreparer | None = None,
    ) -> None:
        super().__init__()
        self.queue = queue
        self.robot = robot
        self.text_to_vad = text_to_vad
        self.input_name = input_name
        self.preparer = preparer or AnimationPreparer(robot)
        self.mapping: Mapping | None = None
        self.shown_uid: str | None = None
        self.transitions_ms: list[float] = []
        """Accept/skip/back/undo key -> next animation installed (includes saving the label)."""
        self.first_paints_ms: list[float] = []
        """Accept/skip/back/undo key -> first line of the next animation drawn."""
        self._pending: tuple[str, int, int] | None = None

    # ------------------------------------------------------------------------------ layout
    def _compose_answer(self) -> ComposeResult:
        yield Static(
            Text(
                "How does this motion feel? Move the sliders, or type words with /, then Enter.", style="dim"
            ),
            id="question",
        )
        for letter, axis, low, high in ANCHORS:
            yield VadSlider(letter, low, high, id=axis)
        yield Input(placeholder="a word or sentence, then Enter (/ to type here, Esc to leave)", id="words")

    def _rows_for_width(self, columns: int) -> int | None:
        return preferred_rows(self.robot, columns)

    def _help_text(self) -> str:
        return LABEL_HELP + f"\n\nThe picture: {picture_description(self.robot)}."

    def slider(self, axis: str) -> VadSlider:
        return self.query_one(f"#{axis}", VadSlider)

    def on_mount(self) -> None:
        self.set_interval(0.1, self._update_bars)
        self.slider("valence").focus()
        store = self.queue.store
        if store.resumed:
            self._status(
                f"resumed: {self.queue.labelled} of {self.queue.total} "
                f"already labelled in {store.output_path}"
            )
        else:
            self._status(f"labels are saved to {store.output_path} after every answer")
        self.call_after_refresh(self._show_current, time.perf_counter())

    def on_unmount(self) -> None:
        self.preparer.close()

    # ------------------------------------------------------------------------------ showing
    def _show_current(self, since: float | None = None, keep_sliders: bool = False) -> None:
        item = self.queue.current
        view = self.view
        self.mapping = None
        if item is None:
            self.shown_uid = None
            remaining = self.queue.total - self.queue.labelled
            if remaining:
                view.show_message(
                    f"End of the queries: {remaining} still without a label",
                    "n: label them now · b: back · q: quit (run again later to finish)",
                )
            else:
                view.show_message(
                    f"All {self.queue.total} queries are labelled",
                    f"saved in {self.queue.store.output_path} · b: back · u: undo · q: quit",
                )
            self._update_bars()
            return
        columns, rows = self._cells()
        animation = self.preparer.get(item.uid, item.trajectory, columns, rows)
        if since is not None:
            view.first_paint_callback = lambda: self.first_paints_ms.append(
                (time.perf_counter() - since) * 1e3
            )
        view.show(animation)
        self.shown_uid = item.uid
        if since is not None:
            self.transitions_ms.append((time.perf_counter() - since) * 1e3)
        if not keep_sliders:
            existing = self.queue.store.label_for(item.uid)
            self._set_sliders(existing.vad if existing else VAD(0.0, 0.0, 0.0))
            if existing is not None:
                self._status(f"this query is labelled {existing.vad}; a new answer replaces it")
        self._prepare_upcoming(item)
        self._update_bars()

    def _prepare_upcoming(self, item: StoredTrajectory) -> None:
        columns, rows = self._cells()
        upcoming = self.queue.upcoming
        if upcoming is not None:
            self.preparer.request(upcoming.uid, upcoming.trajectory, columns, rows)
        if self.queue.index > 0:
            previous = self.queue.items[self.queue.index - 1]
            self.preparer.request(previous.uid, previous.trajectory, columns, rows)

    def on_animation_view_resized(self, event: AnimationView.Resized) -> None:
        item = self.queue.current
        if item is None or self.view.animation is None:
            return
        key = (item.uid, max(16, event.columns), max(4, event.rows))
        if (self.view.animation.columns, self.view.animation.rows) == key[1:]:
            return
        self._pending = key
        future = self.preparer.request(item.uid, item.trajectory, key[1], key[2])
        future.add_done_callback(lambda done: call_in_app(self, self._swap_resized, done))

    def _swap_resized(self, done: Future[TerminalAnimation]) -> None:
        if done.cancelled() or done.exception() is not None:
            return
        animation = done.result()
        if (
            self._pending == (animation.key, animation.columns, animation.rows)
            and self.shown_uid == animation.key
        ):
            self.view.show(animation, keep_position=True)
            self._pending = None

    def _set_sliders(self, vad: VAD) -> None:
        for axis in ("valence", "arousal", "dominance"):
            self.slider(axis).value = getattr(vad, axis)

    def sliders_vad(self) -> VAD:
        return VAD(self.slider("valence").value, self.slider("arousal").value, self.slider("dominance").value)

    def _error(self, message: str) -> None:
        self._status(message, error=True)

    def _update_bars(self) -> None:
        queue = self.queue
        elapsed = self._elapsed()
        position = "done" if queue.done else f"query {queue.index + 1} of {queue.total}"
        title = Text()
        title.append("vad label", style="bold")
        if self.input_name:
            title.append(f"  {printable(self.input_name)} → {printable(queue.store.output_path.name)}")
        title.append(f"  ·  {printable(queue.store.labeller)}  ·  ")
        title.append(position, style="bold")
        title.append(f"  ·  {queue.labelled} labelled")
        if queue.skipped:
            title.append(f", {len(queue.skipped)} skipped")
        title.append(f"  ·  {elapsed}  ·  ")
        store = queue.store
        if store.save_error is not None:
            title.append(f"NOT SAVED: {printable(store.save_error)}", style="bold red")
        elif store.saving:
            title.append("saving…", style="yellow")
        else:
            title.append(f"✓ {store.saved_labels} saved", style="green")
        self._show_bars(title)

    def on_vad_slider_changed(self, event: VadSlider.Changed) -> None:
        self._update_bars()

    # ------------------------------------------------------------------------------ answering
    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._submit_text(event.value.strip())

    def _submit_text(self, text: str) -> None:
        if not text:
            self._accept_sliders()
            return
        if self.mapping is not None and self.mapping.text == text:
            self._accept_sliders()
            return
        try:
            numbers = try_numbers(text)
        except VadError as error:
            self._status(str(error), error=True)
            return
        if numbers is not None:
            self._set_sliders(numbers)
            self.query_one("#words", Input).value = ""
            self._accept(numbers, source="human")
            return
        self._status(f"mapping {text!r} … (the first sentence takes a few seconds: the sentence model loads)")
        self._map_text(text)

    @work(thread=True, exclusive=True, group="map")
    def _map_text(self, text: str) -> None:
        try:
            vad, backend = self.text_to_vad(text)
        except VadError as error:
            call_in_app(self, self._error, str(error))
            return
        call_in_app(self, self._mapped, Mapping(text, vad, backend))

    def _mapped(self, mapping: Mapping) -> None:
        if self.query_one("#words", Input).value.strip() != mapping.text:
            return  # the text changed meanwhile
        self.mapping = mapping
        self._set_sliders(mapping.vad)
        self._status(
            f"{mapping.text!r} → {mapping.vad}  [{mapping.backend}]\n"
            "Enter again accepts it; move the sliders first to adjust it"
        )

    def action_accept(self) -> None:
        words = self.query_one("#words", Input).value.strip()
        if words and (self.mapping is None or self.mapping.text != words):
            self._submit_text(words)
            return
        self._accept_sliders()

    def _accept_sliders(self) -> None:
        vad = self.sliders_vad()
        mapping = self.mapping
        if mapping is None:
            self._accept(vad, source="human")
        elif max(abs(a - b) for a, b in zip(vad.as_array(), mapping.vad.as_array(), strict=True)) < 1e-6:
            self._accept(mapping.vad, source="language", text=mapping.text, backend=mapping.backend)
        else:
            self._accept(
                vad, source="human", text=mapping.text, backend=f"{mapping.backend}; adjusted by hand"
            )

    def _accept(self, vad: VAD, *, source: str, text: str = "", backend: str = "") -> None:
        item = self.queue.current
        if item is None:
            self._status("nothing to label here: b goes back, n to queries without a label, q quits")
            return
        start = time.perf_counter()
        label = make_label(
            item.uid, vad, labeller=self.queue.store.labeller, source=source, text=text, text_backend=backend
        )
        number = self.queue.index + 1
        try:
            self.queue.accept(label)
        except VadError as error:
            self._status(f"not saved: {error}", error=True)
            return
        self.query_one("#words", Input).value = ""
        self._status(f"saved {vad} for query {number} ({self.queue.labelled} of {self.queue.total} labelled)")
        self._show_current(start)
        self.slider("valence").focus()

    # ------------------------------------------------------------------------------ navigation
    def action_skip(self) -> None:
        start = time.perf_counter()
        if self.queue.done:
            return
        self.queue.skip()
        self._status("skipped; it comes back at the end")
        self._show_current(start)

    def action_go_back(self) -> None:
        start = time.perf_counter()
        if not self.queue.back():
            self._status("this is the first query")
            return
        self._status("back one query")
        self._show_current(start)

    def action_next_unlabelled(self) -> None:
        start = time.perf_counter()
        if self.queue.restart_skipped():
            self._show_current(start)
        else:
            self._status("every query has a label")

    def action_undo(self) -> None:
        start = time.perf_counter()
        try:
            removed = self.queue.undo()
        except VadError as error:
            self._status(f"undo not saved: {error}", error=True)
            return
        if removed is None:
            self._status("nothing to undo")
            return
        self._show_current(start, keep_sliders=True)
        self._set_sliders(removed.vad)
        self._status(f"removed the label {removed.vad} of query {self.queue.index + 1}; answer it again")

    def action_focus_words(self) -> None:
        self.query_one("#words", Input).focus()

    def action_focus_sliders(self) -> None:
        self.slider("valence").focus()

    def _playback_changed(self) -> None:
        self._update_bars()  # the labeller shows a pause, speed or step at once
