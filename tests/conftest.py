"""Shared fixtures. Tests run on one torch thread, and never touch the user's real vad data folder."""

from __future__ import annotations

import os
import tempfile

import pytest

os.environ["VAD_DATA_DIR"] = tempfile.mkdtemp(prefix="vad-test-data-")


@pytest.fixture(autouse=True, scope="session")
def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)
