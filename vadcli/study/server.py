"""``vad study serve``: one server per study folder (a lock), the shared motions planned, the dashboard
link printed, then uvicorn until Ctrl-C."""

from __future__ import annotations

import sys
from pathlib import Path

from vadcli.errors import InvalidOptionError

LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def allowed_hosts(host: str) -> tuple[str, ...] | None:
    """Host names a request may name: the loopback names when bound to loopback (DNS rebinding is
    refused), anything when bound to every address, else the address given and the loopback names."""
    if host in ("0.0.0.0", "::", ""):
        return None
    return tuple(dict.fromkeys((host, *LOOPBACK)))


def run(folder: Path, host: str, port: int) -> None:
    import uvicorn

    from vadcli.locks import acquire
    from vadcli.study.app import create_app
    from vadcli.study.engine import Study
    from vadcli.study.store import dashboard_secret

    if not folder.is_dir():
        raise InvalidOptionError(f"{folder}: not a folder (make a study with `vad study init {folder}`)")
    with acquire(folder / "server", labeller="vad study serve"):
        study = Study(folder)
        try:
            sys.stderr.write("preparing the practice and attention-check motions …\n")
            study.prepare_common()
            secret = dashboard_secret(folder)
            shown = f"[{host}]" if ":" in host else host
            base = f"http://{shown}:{port}"
            sys.stderr.write(
                f"study {folder} running\n"
                f"  participants: {base}/join   (Prolific: {base}/join?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}"
                "&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}})\n"
                f"  dashboard (keep secret): {base}/dashboard/{secret}\n"
            )
            sys.stderr.flush()
            app = create_app(study, allowed_hosts=allowed_hosts(host))
            # A page waiting for its round holds a request open (a long poll): do not wait for it on exit.
            uvicorn.run(
                app, host=host, port=port, log_level="warning", access_log=False, timeout_graceful_shutdown=2
            )
        finally:
            study.close()
