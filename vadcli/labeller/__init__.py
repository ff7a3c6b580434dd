"""Human labelling and human evaluation in a terminal: a textual app, a plain line mode, autosaved labels.

``label_interactive`` is the entry point of ``vad label`` for people; ``HumanEvaluator`` answers the
evaluation questions of ``vad evaluate --evaluator human``; ``write_mp4`` exports an animation as video.
Nothing heavy (textual, Pillow) is imported until it is used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vadcli.labeller.entry import label_interactive
    from vadcli.labeller.human_eval import HumanEvaluator
    from vadcli.labeller.questions import Question
    from vadcli.labeller.store import LabelQueue, LabelStore
    from vadcli.labeller.video import write_mp4

__all__ = ["HumanEvaluator", "LabelQueue", "LabelStore", "Question", "label_interactive", "write_mp4"]

_WHERE = {
    "label_interactive": "vadcli.labeller.entry",
    "HumanEvaluator": "vadcli.labeller.human_eval",
    "Question": "vadcli.labeller.questions",
    "LabelQueue": "vadcli.labeller.store",
    "LabelStore": "vadcli.labeller.store",
    "write_mp4": "vadcli.labeller.video",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'vadcli.labeller' has no attribute {name!r}")
