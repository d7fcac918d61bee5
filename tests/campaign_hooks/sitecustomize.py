"""Worker hooks for the campaign tests: make chosen episodes slow, pause or kill their worker process.

Python runs this module at start-up in every process whose PYTHONPATH holds this folder (a
campaign started by a test, its forkserver, its worker processes, Dask's worker processes).
When the environment variable ``DELTAFTC_TEST_WORKER_HOOK`` holds a JSON object, the campaign
worker's `run_payload` and `run_payload_batch` are wrapped so that, before an episode runs:

    sleep          seconds to wait (keeps interruptions between episodes predictable)
    crash_always   episode indices whose worker process dies every time
    crash_once     episode indices whose worker dies the first time only (a marker file
                   ``crashed-<i>`` in ``marker_dir`` remembers it across processes)
    how            "exit" (os._exit(3)) or "kill" (SIGKILL to itself)
    pause_always   episode indices whose worker process stops itself (SIGSTOP) every time
    pause_once     episode indices whose worker stops itself the first time only (marker file
                   ``paused-<i>`` in ``marker_dir``)
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path
from typing import Any

ENV = "DELTAFTC_TEST_WORKER_HOOK"


def _first_time(hook: dict[str, Any], what: str, index: int) -> bool:
    """True the first time (across processes) that ``what`` happens to episode ``index``."""
    try:
        os.close(os.open(Path(hook["marker_dir"]) / f"{what}-{index}", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def before_episode(hook: dict[str, Any], index: int) -> None:
    """Sleep, then stop this process if episode ``index`` is to pause, end it if it is to crash."""
    if hook.get("sleep"):
        time.sleep(float(hook["sleep"]))
    pause = index in hook.get("pause_always", [])
    if index in hook.get("pause_once", []) and _first_time(hook, "paused", index):
        pause = True
    if pause:
        os.kill(os.getpid(), signal.SIGSTOP)  # until the campaign's timeout kills it
    die = index in hook.get("crash_always", [])
    if index in hook.get("crash_once", []) and _first_time(hook, "crashed", index):
        die = True
    if die:
        if hook.get("how", "exit") == "kill":
            os.kill(os.getpid(), signal.SIGKILL)
        os._exit(3)


def install(hook: dict[str, Any]) -> None:
    """Wrap the campaign worker's entry points with `before_episode`."""
    from deltaftc.campaign import worker

    run_payload, run_payload_batch = worker.run_payload, worker.run_payload_batch

    def hooked_payload(p: dict[str, Any]) -> dict[str, Any]:
        before_episode(hook, p["index"])
        return run_payload(p)

    def hooked_batch(task: dict[str, Any]) -> dict[str, Any]:
        for p in task["batch"]:
            before_episode(hook, p["index"])
        return run_payload_batch(task)

    worker.run_payload, worker.run_payload_batch = hooked_payload, hooked_batch


if os.environ.get(ENV):
    # installing imports deltaftc (and mujoco); with MUJOCO_GL unset mujoco imports glfw, whose
    # library probe starts Python subprocesses -- which would run this hook again, without end
    os.environ.setdefault("MUJOCO_GL", "egl")
    install(json.loads(os.environ[ENV]))
