"""Shared fixtures. Tests run on one torch thread and never touch the user's vad data or cache folders."""

from __future__ import annotations

import os
import tempfile

import pytest

os.environ["VAD_DATA_DIR"] = tempfile.mkdtemp(prefix="vad-test-data-")
os.environ.setdefault("VAD_CACHE_DIR", tempfile.mkdtemp(prefix="vad-test-cache-"))
os.environ.setdefault("VAD_COMPILE", "off")
"""Compiled kernels and NLPs of the tests go to a cache of their own (the workers share the controller's),
and nothing is compiled in the background: the tests of compiling ask for it."""


@pytest.fixture(autouse=True, scope="session")
def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)
