"""``vad study``: teach and evaluate with many participants at once, in their browsers.

A study is a folder: ``study.toml`` (``config``), the participants' registry and one folder of files per
participant (``store``), the per-participant state machine that uses the command functions (``engine``),
a background pool that trains and plans off the event loop (``worker``), the Starlette app (``app``),
and the researcher's metrics, Krippendorff's alpha among them (``metrics``).
"""
