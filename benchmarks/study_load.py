"""Load on `vad study serve`: many simulated participants (threads with httpx on 127.0.0.1, each answering
as the robot's simulated human) finish a study at once against a real server process.

Reports answer latency (median, p95, max, over every label and evaluation POST), the wait for a new
round (from a round's last answer until its next motion is ready; the first round, planned while the
participant reads the consent, is reported apart), lost and duplicated answers (checked in the
participants' files afterwards), the server's memory (RSS of the server and its workers), the load average,
and where the background time went (queued, training, planning; from the dashboard's data).

A waiting participant asks ``/state?wait=1`` (the long poll the page uses), so the wait is measured to
the moment the server knows the round is ready.

    .venv/bin/python -m benchmarks.study_load --participants 50 --queries 4 --think 2
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_server(folder: Path, port: int) -> subprocess.Popen[bytes]:
    log = (folder.parent / f"server-{port}.log").open("ab")
    process = subprocess.Popen(
        [sys.executable, "-m", "vadcli", "study", "serve", str(folder), "--port", str(port)],
        stdout=log,
        stderr=log,
        cwd=ROOT,
    )
    import httpx

    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the server exited ({process.returncode}); see {log.name}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/", timeout=2).status_code == 200:
                return process
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    process.kill()
    raise RuntimeError("the server did not start")


def rss_mib(pid: int) -> float:
    """Resident memory of a process and its children (MiB), from /proc."""
    total = 0
    pids = [pid]
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().split(")")[-1].split()
                if int(fields[1]) == pid:
                    pids.append(int(entry.name))
            except (OSError, ValueError, IndexError):
                continue
    for one in pids:
        try:
            for line in Path(f"/proc/{one}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024.0


class SimulatedParticipant:
    """One participant over HTTP, answering as the robot's simulated human (it reads the motions from
    the study's files, as a person would see them on the canvas)."""

    def __init__(self, base: str, folder: Path, think_s: float, seed: int, motions: bool = False) -> None:
        import httpx

        self.http = httpx.Client(base_url=base, timeout=60, follow_redirects=False)
        self.base_url = base
        self.folder = folder
        self.think_s = think_s
        self.rng = np.random.default_rng(seed)
        self.latencies: list[float] = []
        self.round_waits: list[float] = []
        self.first_waits: list[float] = []
        self.acknowledged: list[tuple[str, str]] = []
        self.participant = ""
        self.error = ""
        self._sessions: dict[Path, Any] = {}
        self.motions = motions
        """Fetch each motion (and the next one) as the page does: its JSON and its sprite sheet."""
        self._fetched: set[str] = set()

    def fetch_motions(self, *uids: str | None) -> None:
        for uid in uids:
            if not self.motions or not uid:
                continue
            uid = uid.replace("-repeat", "")
            if uid in self._fetched:
                continue
            reply = self.http.get(f"{self.page}/motion/{uid}.json")
            if reply.status_code != 200:
                raise RuntimeError(f"motion {uid}.json: {reply.status_code}")
            if reply.json().get("scene") is None:  # as the page: a sheet only where it cannot draw the robot
                sheet = self.http.get(f"{self.page}/motion/{uid}.png")
                if sheet.status_code != 200:
                    raise RuntimeError(f"motion {uid}.png: {sheet.status_code}")
            self._fetched.add(uid)

    def post(self, path: str, body: dict[str, Any], *, timed: bool = False) -> dict[str, Any]:
        start = time.perf_counter()
        reply = self.http.post(
            self.page + path,
            content=json.dumps(body),
            headers={"Content-Type": "application/json", "X-Study-Csrf": self.csrf, "Origin": self.base_url},
        )
        if timed:
            self.latencies.append(time.perf_counter() - start)
        if reply.status_code != 200:
            raise RuntimeError(f"{path}: {reply.status_code} {reply.text}")
        return reply.json()  # type: ignore[no-any-return]

    def trajectory(self, uid: str) -> Any:
        from vadcli.session.io import read_session

        home = self.folder / "participants" / self.participant
        for path in [self.folder / "common.h5", *sorted(home.glob("round-*.h5")), home / "evaluation.h5"]:
            if not path.exists():
                continue
            if path not in self._sessions or path.name == "evaluation.h5":
                self._sessions[path] = read_session(path)
            for item in self._sessions[path].trajectories:
                if item.uid == uid:
                    return item.trajectory
        raise KeyError(uid)

    def think(self) -> None:
        if self.think_s > 0:
            time.sleep(float(self.rng.uniform(0.5, 1.5)) * self.think_s)

    def run(self) -> None:
        try:
            self._run()
        except Exception as error:  # reported in the results, never hidden
            self.error = f"{type(error).__name__}: {error}"
        finally:
            self.http.close()

    def _run(self) -> None:
        from vadcli.evaluation import SimulatedEvaluator
        from vadcli.registry import load_robot

        robot = load_robot("vacuumbot")
        evaluator = SimulatedEvaluator(robot)
        joined = self.http.get("/join")
        self.page = joined.headers["location"]
        html = self.http.get(self.page).text
        self.csrf = html.split('data-csrf="', 1)[1].split('"', 1)[0]
        self.post("/consent", {"agree": True})
        state = self.post("/practice", {})
        self.participant = self._participant_id()
        waited_since: float | None = None
        first = True
        while state["stage"] != "done":
            if state["stage"] == "waiting":
                waited_since = waited_since or time.perf_counter()
                state = self.http.get(self.page + "/state", params={"wait": "1"}).json()
                continue
            if waited_since is not None:
                (self.first_waits if first else self.round_waits).append(time.perf_counter() - waited_since)
                waited_since = None
            first = False
            if state["stage"] == "label":
                self.fetch_motions(state["item"], state.get("next"))
            elif state["stage"] == "evaluate":
                self.fetch_motions(state["question"]["motion"], (state.get("next") or {}).get("motion"))
            self.think()
            if state["stage"] == "label":
                item = state["item"]
                vad = robot.perceive(self.trajectory(item.replace("-repeat", "")))
                reply = self.post(
                    "/label", {"item": item, "vad": [float(v) for v in vad.as_array()]}, timed=True
                )
                self.acknowledged.append(("label", item))
                if state.get("position") == state.get("total"):
                    waited_since = time.perf_counter()  # the round's last answer
            elif state["stage"] == "evaluate":
                question = state["question"]
                trajectory = self.trajectory(question["motion"])
                if question["kind"] == "likert":
                    rating = round(evaluator.likert(trajectory, question["low"], question["high"]))
                    body: dict[str, Any] = {"key": question["key"], "rating": rating}
                else:
                    ranked = evaluator.choose(trajectory, question["emotions"])
                    body = {"key": question["key"], "picked": ranked[: question["picks"]]}
                reply = self.post("/answer", body, timed=True)
                self.acknowledged.append(("answer", question["key"]))
            else:
                raise RuntimeError(f"unexpected stage {state['stage']}")
            state = reply["state"]

    def _participant_id(self) -> str:
        from vadcli.study.store import Registry

        token = self.page.rsplit("/", 1)[-1]
        found = Registry(self.folder).by_token(token)
        assert found is not None
        return found.id


def check_files(folder: Path, people: list[SimulatedParticipant]) -> dict[str, int]:
    """Lost and duplicated answers: every acknowledged answer must be in the files exactly once."""
    from vadcli.session.io import read_session

    lost = duplicated = 0
    for person in people:
        if not person.participant:
            continue
        home = folder / "participants" / person.participant
        session = read_session(home / "session.h5")
        counts: dict[str, int] = {}
        for label in session.labels:
            counts[label.trajectory] = counts.get(label.trajectory, 0) + 1
        expected: dict[str, int] = {}
        for kind, item in person.acknowledged:
            if kind == "label":
                uid = item.replace("-repeat", "")
                expected[uid] = expected.get(uid, 0) + 1
        for uid, count in expected.items():
            lost += max(0, count - counts.get(uid, 0))
        duplicated += sum(max(0, counts[uid] - expected.get(uid, 0)) for uid in counts)
        answers_path = home / "answers.jsonl"
        lines = answers_path.read_text().splitlines() if answers_path.exists() else []
        keys = [json.loads(line)["key"] for line in lines if line.strip()]
        acknowledged = [item for kind, item in person.acknowledged if kind == "answer"]
        lost += len(set(acknowledged) - set(keys))
        duplicated += len(keys) - len(set(keys))
    return {"lost": lost, "duplicated": duplicated}


def run_load(
    participants: int = 50,
    rounds: int = 2,
    queries: int = 4,
    think_s: float = 0.0,
    workers: int = 2,
    folder: Path | None = None,
    motions: bool = False,
) -> dict[str, Any]:
    from vadcli.study import config as study_config

    temporary = None
    if folder is None:
        temporary = tempfile.TemporaryDirectory(prefix="vad-study-load-")
        folder = Path(temporary.name) / "study"
    settings = study_config.StudyConfig(
        rounds=rounds, queries_per_round=queries, attention_checks=1, evaluation_emotions=2,
        evaluation_tasks=1, base_iterations=20, style_iterations=40, train_iterations=300, workers=workers,
        max_participants=max(participants, 1),
    )  # fmt: skip
    study_config.write(folder, settings)
    port = free_port()
    load_before = Path("/proc/loadavg").read_text().split()[:3]
    server = start_server(folder, port)
    loads: list[float] = []
    try:
        warm_up_s = wait_until_warm(folder, port)
        people = [
            SimulatedParticipant(f"http://127.0.0.1:{port}", folder, think_s, seed, motions)
            for seed in range(participants)
        ]
        threads = [threading.Thread(target=person.run) for person in people]
        start = time.perf_counter()
        peak = rss_mib(server.pid)
        for thread in threads:
            thread.start()
        while any(thread.is_alive() for thread in threads):
            peak = max(peak, rss_mib(server.pid))
            loads.append(float(Path("/proc/loadavg").read_text().split()[0]))
            time.sleep(0.5)
        elapsed = time.perf_counter() - start
        load_after = Path("/proc/loadavg").read_text().split()[:3]
        jobs = background_jobs(folder, port)
    finally:
        server.terminate()
        server.wait(30)
    latencies = np.array([s for p in people for s in p.latencies]) * 1000.0
    waits = np.array([s for p in people for s in p.round_waits])
    first_waits = np.array([s for p in people for s in p.first_waits])
    result = {
        "participants": participants,
        "think_s": think_s,
        "motions_fetched": motions,
        "finished": sum(1 for p in people if not p.error),
        "errors": [p.error for p in people if p.error][:5],
        "answers": int(latencies.size),
        "latency_ms": {
            "median": float(np.median(latencies)) if latencies.size else None,
            "p95": float(np.percentile(latencies, 95)) if latencies.size else None,
            "max": float(latencies.max()) if latencies.size else None,
        },
        "round_wait_s": summary(waits),
        "first_round_wait_s": summary(first_waits),
        "seconds": elapsed,
        "workers_warm_after_s": warm_up_s,
        "server_rss_peak_mib": peak,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "loadavg_during": {"mean": float(np.mean(loads)), "max": max(loads)} if loads else None,
        "background_jobs": jobs,
        **check_files(folder, people),
    }
    if temporary is not None:
        temporary.cleanup()
    return result


def summary(values: Any) -> dict[str, float | None]:
    values = np.asarray(values, dtype=np.float64)
    if not values.size:
        return {"median": None, "p95": None, "max": None}
    return {
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(values.max()),
    }


def wait_until_warm(folder: Path, port: int, limit_s: float = 300.0) -> float:
    """Seconds until the server's pool has warmed up (a study's server runs before people come)."""
    import httpx

    start = time.perf_counter()
    secret = (folder / "dashboard.secret").read_text().strip()
    while time.perf_counter() - start < limit_s:
        reply = httpx.get(f"http://127.0.0.1:{port}/dashboard/{secret}/data.json", timeout=60)
        if reply.status_code == 200 and reply.json()["background"].get("warm", True):
            break
        time.sleep(0.2)
    return time.perf_counter() - start


def background_jobs(folder: Path, port: int) -> Any:
    """The dashboard's account of the background jobs (queued / training / planning seconds)."""
    import httpx

    secret = (folder / "dashboard.secret").read_text().strip()
    reply = httpx.get(f"http://127.0.0.1:{port}/dashboard/{secret}/data.json", timeout=60)
    return reply.json()["background"]["jobs"] if reply.status_code == 200 else None


def report(result: dict[str, Any]) -> str:
    """The numbers the issue names, one line each."""

    def triple(values: dict[str, float | None], unit: str, scale: float = 1.0) -> str:
        if values["median"] is None:
            return "none"
        shown = [
            f"{scale * float(values[k] or 0):.{0 if unit == 'ms' else 1}f}" for k in ("median", "p95", "max")
        ]
        return " / ".join(shown) + f" {unit}"

    lines = [
        f"participants {result['participants']} (finished {result['finished']}), "
        f"answers {result['answers']}, lost {result['lost']}, duplicated {result['duplicated']}",
        f"answer latency median / p95 / max: {triple(result['latency_ms'], 'ms')}",
        f"new round ready after the last answer, median / p95 / max: {triple(result['round_wait_s'], 's')}",
        f"first round ready after practice, median / p95 / max: {triple(result['first_round_wait_s'], 's')}",
        f"server RSS peak (server + workers): {result['server_rss_peak_mib']:.0f} MiB; "
        f"workers warm {result['workers_warm_after_s']:.1f} s after the server answered",
        f"load average (1 min) before {result['loadavg_before'][0]}, during "
        + (
            f"{result['loadavg_during']['mean']:.1f} mean / {result['loadavg_during']['max']:.1f} max"
            if result["loadavg_during"]
            else "?"
        )
        + f", after {result['loadavg_after'][0]}; whole run {result['seconds']:.0f} s",
    ]
    for kind, row in (result.get("background_jobs") or {}).items():
        parts = [
            f"{name} {row[key]['median']:.2f} / {row[key]['max']:.2f} s"
            for name, key in (
                ("queued", "queued_s"),
                ("train", "train_s"),
                ("plan", "plan_s"),
                ("all", "seconds"),
            )
            if row.get(key)
        ]
        lines.append(f"  {kind} jobs ({row['count']}), median / max: " + ", ".join(parts))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=50)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--queries", type=int, default=4)
    parser.add_argument(
        "--think", type=float, default=0.0, help="mean seconds a participant thinks per answer"
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--motions", action="store_true", help="fetch every motion's JSON and sprite sheet, as the page does"
    )
    options = parser.parse_args()
    result = run_load(
        options.participants,
        options.rounds,
        options.queries,
        options.think,
        options.workers,
        motions=options.motions,
    )
    print(json.dumps(result, indent=2))
    print(report(result), file=sys.stderr)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
