"""Faults of a real ``vad study serve`` process: killed with SIGKILL mid-study and started again, no
acknowledged answer is lost and the participant resumes where they were; two tabs answering the same
motion over HTTP store one answer; many participants at once lose and duplicate nothing."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest

from benchmarks.study_load import free_port, run_load, start_server
from tests.helpers import vad
from vadcli.session.io import read_session

INIT = [
    "--rounds", "2", "--queries", "2", "--attention-checks", "1", "-N", "2", "-M", "1",
    "--base-iterations", "10", "--style-iterations", "10", "--train-iterations", "50", "--workers", "1",
]  # fmt: skip


class Client:
    def __init__(self, base: str) -> None:
        import httpx

        self.base = base
        self.http = httpx.Client(base_url=base, timeout=60, follow_redirects=False)
        self.page = self.http.get("/join").headers["location"]
        self.csrf = self.http.get(self.page).text.split('data-csrf="', 1)[1].split('"', 1)[0]

    def post(self, path: str, body: Any) -> Any:
        headers = {"Content-Type": "application/json", "X-Study-Csrf": self.csrf, "Origin": self.base}
        return self.http.post(self.page + path, content=json.dumps(body), headers=headers)

    def state(self, wait: float = 120.0) -> dict[str, Any]:
        deadline = time.monotonic() + wait
        while True:
            found = self.http.get(self.page + "/state").json()
            if found["stage"] != "waiting" or time.monotonic() > deadline:
                return found  # type: ignore[no-any-return]
            time.sleep(0.1)


@pytest.mark.slow
def test_kill_9_mid_study_loses_no_acknowledged_answer(tmp_path: Path) -> None:
    folder = tmp_path / "study"
    made = vad("study", "init", str(folder), *INIT)
    assert made.returncode == 0, made.stderr.decode()
    port = free_port()
    server = start_server(folder, port)
    acknowledged: list[tuple[str, list[float]]] = []
    try:
        client = Client(f"http://127.0.0.1:{port}")
        assert client.post("/consent", {"agree": True}).status_code == 200
        assert client.post("/practice", {}).status_code == 200
        for number in range(3):  # the whole first round: 2 queries and the attention check
            state = client.state()
            assert state["stage"] == "label", state
            values = [0.1 * number, -0.2, 0.3]
            first = client.post("/label", {"item": state["item"], "vad": values})
            again = client.post("/label", {"item": state["item"], "vad": [0.9, 0.9, 0.9]})  # a second tab
            assert first.status_code == again.status_code == 200
            assert first.json()["stored"] is True and again.json()["stored"] is False
            acknowledged.append((state["item"], values))
    finally:
        os.kill(server.pid, signal.SIGKILL)
        server.wait(30)
    participant = "p0001"
    session = read_session(folder / "participants" / participant / "session.h5")
    stored = [(label.trajectory, [float(v) for v in label.vad.as_array()]) for label in session.labels]
    assert stored == [(item, pytest.approx(values)) for item, values in acknowledged]
    # restarted: the lock of the killed server is taken over, the participant resumes in round 2
    server = start_server(folder, port)
    try:
        client.http.close()
        import httpx

        client.http = httpx.Client(base_url=client.base, timeout=60, follow_redirects=False)
        state = client.state()
        assert state["stage"] == "label" and state["round"] == 2 and state["position"] == 1, state
        reply = client.post("/label", {"item": state["item"], "vad": [0.0, 0.0, 0.0]})
        assert reply.status_code == 200 and reply.json()["stored"] is True
    finally:
        server.terminate()
        server.wait(30)
    assert len(read_session(folder / "participants" / participant / "session.h5").labels) == 4


@pytest.mark.slow
def test_many_participants_at_once_lose_and_duplicate_nothing(tmp_path: Path) -> None:
    """The load benchmark's driver (`benchmarks/study_load.py`), smaller: its timings go to the benchmark."""
    result = run_load(participants=8, rounds=2, queries=2, workers=1, folder=tmp_path / "study")
    assert result["errors"] == []
    assert result["finished"] == 8
    assert result["lost"] == 0 and result["duplicated"] == 0
    # per participant: 2 + 2 queries, the attention check twice, and 4 evaluation answers
    assert result["answers"] == 8 * (2 + 2 + 2 + 4)


def _children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        found.update(int(child) for child in text)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_the_pool_processes_end_with_a_killed_server(tmp_path: Path) -> None:
    folder = tmp_path / "study"
    assert vad("study", "init", str(folder), *INIT[:-2], "--workers", "2").returncode == 0
    server = start_server(folder, free_port())
    deadline = time.monotonic() + 60
    workers: set[int] = set()
    while len(workers) < 2 and time.monotonic() < deadline:  # the pool starts (and warms) its processes
        workers = {
            pid for pid in _children(server.pid) if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()
        }
        time.sleep(0.2)
    assert len(workers) >= 2
    os.kill(server.pid, signal.SIGKILL)
    server.wait(30)
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)]  # none outlives the server
