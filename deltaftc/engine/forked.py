"""Every controller of a study in a few forked processes: `deltaftc.study.run_all` with workers > 1.

    results = run_forked(sc, robot, ref, "auto", None, progress, workers=2, meanwhile=preload)

The controllers are split into ``workers`` groups of about equal size, the controllers whose
compiled loops are the same (one law, one observer) in one group, so that each process loads
(or, the first time on a machine, compiles) only its own loops and no two compile the same one.
Each group runs in a process forked from this one -- it inherits the scenario, the robot, the
reference and every module already imported; nothing is pickled on the way in -- which runs its
episodes with `run_episode` (the same numbers as in this process: an episode depends only on its
scenario, controller and seed) and sends back through a pipe: its loops ready, its progress
every 100 periods, and each `EpisodeResult` (pickled, ~3 MB for a 4 s episode).  Meanwhile this
process calls ``meanwhile()``.  One progress display: the compile line when every group has its
loops, then the episodes' bar (its ETA from its first period, not from the forks).  The first
failure in a group ends the other groups and is raised here: as itself where it is an OSError (a
full disk reads as one) or a user-facing error (`deltaftc.errors`), else as `GroupError` with the
group's traceback; a Ctrl-C ends the groups with the run.  Processes are forked only on Linux
(macOS lists ``fork``, but forking a process that has loaded its system frameworks is unsafe there).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import sys
import threading
import time
import traceback
from collections.abc import Callable
from typing import Any

from deltaftc.engine import kernel
from deltaftc.engine.episode import load_compiled, run_episode
from deltaftc.engine.progress import Progress
from deltaftc.errors import DeltaFTCError, EnvironmentFailure
from deltaftc.record import EpisodeResult
from deltaftc.streams import flush_standard_streams


class GroupError(RuntimeError):
    """A forked process failed (its traceback in the message)."""


def available() -> bool:
    """Whether processes can be forked safely here (Linux, with the ``fork`` start method)."""
    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


def cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_workers() -> int:
    """Processes for a study's episodes: one per CPU, at most 4 (a run has few loops); 1 where
    processes cannot be forked."""
    return max(1, min(4, cpus())) if available() else 1


def error_message(exc: BaseException) -> tuple[Any, ...]:
    """What a child sends about its failure: ("error", type name, message, traceback, pickled
    exception or None)."""
    try:
        raw = pickle.dumps(exc) if isinstance(exc, (OSError, DeltaFTCError, EnvironmentFailure)) else None
    except Exception:  # noqa: BLE001 - an exception that does not pickle travels as text
        raw = None
    return ("error", type(exc).__name__, str(exc), traceback.format_exc(), raw)


def raise_error(msg: tuple[Any, ...], wrapper: type[Exception], what: str) -> None:
    """Raise a child's failure here: itself where it is an OSError (a full disk reads as one) or a
    user-facing error, else `wrapper` with the child's traceback."""
    kind, message, tb, raw = msg[1:5]
    exc = None
    if raw is not None:
        with contextlib.suppress(Exception):
            exc = pickle.loads(raw)
    if isinstance(exc, BaseException):
        raise exc
    raise wrapper(f"{what}: {kind}: {message}\n{tb}")


def fork_processes(target: Callable[..., None], args: list[tuple[Any, ...]]) -> tuple[list[Any], list[Any]]:
    """One daemon process forked per argument tuple, running ``target(*a, send)`` with the sending
    end of its own pipe; returns the processes and the receiving ends.  The standard streams are
    flushed first (a child must not write this process's buffered output again); where a fork
    fails, the processes already started are ended and the pipes closed before the error is raised."""
    fork = mp.get_context("fork")
    flush_standard_streams()
    procs: list[Any] = []
    pipes: list[Any] = []
    try:
        for a in args:
            recv, send = fork.Pipe(duplex=False)
            pipes.append(recv)
            p = fork.Process(target=target, args=(*a, send), daemon=True)
            try:
                p.start()
            finally:
                send.close()
            procs.append(p)
    except BaseException:
        for p in procs:
            p.terminate()
            p.join()
        for recv in pipes:
            recv.close()
        raise
    return procs, pipes


def groups(sc: Any, workers: int) -> list[list[Any]]:
    """The scenario's controllers in at most `workers` groups: those of one loop together, the
    loops dealt largest first to the smallest group; each group in the scenario's order."""
    by_key: dict[Any, list[Any]] = {}
    for spec in sc.controllers:
        by_key.setdefault(kernel.loop_key(sc, spec) or ("python", spec.name), []).append(spec)
    out: list[list[Any]] = [[] for _ in range(max(1, min(workers, len(by_key))))]
    for specs in sorted(by_key.values(), key=len, reverse=True):
        min(out, key=len).extend(specs)
    order = {s.name: i for i, s in enumerate(sc.controllers)}
    return [sorted(g, key=lambda s: order[s.name]) for g in out if g]


def run_forked(
    sc: Any,
    robot: Any,
    ref: Any,
    engine: str,
    seed: int | None,
    progress: Progress,
    workers: int,
    meanwhile: Callable[[], object] | None = None,
) -> dict[str, EpisodeResult]:
    """{name: EpisodeResult} in the scenario's order (see the module docstring)."""
    work = groups(sc, workers)
    n = len(ref.t)
    total = n * len(sc.controllers)
    state: dict[str, Any] = {"loaded": 0, "cpu": 0.0, "errors": [], "results": {}, "early": 0}
    lock = threading.Lock()
    failed = threading.Event()
    t0 = time.perf_counter()
    compiled = (
        [] if engine == "python" else [s.type for s in sc.controllers if kernel.unsupported_reason(sc, s) is None]
    )
    bar: dict[str, Any] = {}  # the episodes' phase, opened once every group has its loops (its ETA from then)

    def open_bar() -> None:
        if compiled:
            types = list(dict.fromkeys(compiled))
            what = f"{len(types)} episode loop(s) ready ({', '.join(types)}) in {len(work)} processes"
            progress.done("compile", what, time.perf_counter() - t0)
        cm = progress.phase("episodes", f"{len(sc.controllers)} x {n} periods", total=total, unit="period")
        bar["cm"], bar["advance"] = cm, cm.__enter__()
        bar["advance"](state["early"])

    def listen(conn: Any) -> None:
        try:
            while True:
                msg = conn.recv()
                with lock:
                    if failed.is_set() and msg[0] != "error":
                        continue
                    if msg[0] == "advance":
                        if bar:
                            bar["advance"](msg[1])
                        else:  # a group that had its loops first: counted when the bar opens
                            state["early"] += msg[1]
                    elif msg[0] == "loaded":
                        state["loaded"] += 1
                        if state["loaded"] == len(work):
                            open_bar()
                    elif msg[0] == "result":
                        state["results"][msg[1]] = msg[2]
                        state["cpu"] += msg[3]
                    elif msg[0] == "error":
                        state["errors"].append(msg)
                        failed.set()
                        return
                    elif msg[0] == "end":
                        return
        except EOFError:  # the process ended without a word: its results are missing
            return
        except Exception as exc:  # noqa: BLE001 - a message cut short (the process was killed mid-send)
            with lock:
                state["errors"].append(("error", type(exc).__name__, str(exc), traceback.format_exc(), None))
            failed.set()
        finally:
            conn.close()

    procs: list[Any] = []
    threads: list[threading.Thread] = []
    try:
        # every process forked before any thread of this run starts
        procs, pipes = fork_processes(_group, [(sc, g, robot, ref, engine, seed) for g in work])
        for recv in pipes:
            t = threading.Thread(target=listen, args=(recv,), daemon=True)
            t.start()
            threads.append(t)
        if meanwhile is not None:
            with contextlib.suppress(Exception):  # what it prepares is done again, and fails properly, where used
                meanwhile()
        while any(p.is_alive() for p in procs) and not failed.is_set():
            failed.wait(0.02)
        for t in threads:
            t.join(timeout=None if not failed.is_set() else 1.0)
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join()
        for t in threads:
            t.join(timeout=1.0)
        ok = not state["errors"] and len(state["results"]) == len(sc.controllers)
        if bar and not ok:
            bar["cm"].gen.close()  # the bar ends without the phase's line
    if state["errors"]:
        raise_error(state["errors"][0], GroupError, "an episode failed")
    missing = [s.name for s in sc.controllers if s.name not in state["results"]]
    if missing:
        codes = [p.exitcode for p in procs]
        raise GroupError(f"the processes running {missing} ended without their results (exit codes {codes})")
    bar["advance"].state["what"] += f", {state['cpu']:.2f} s CPU in {len(work)} processes"
    bar["cm"].__exit__(None, None, None)
    return {s.name: state["results"][s.name] for s in sc.controllers}


def _group(sc: Any, specs: list[Any], robot: Any, ref: Any, engine: str, seed: int | None, conn: Any) -> None:
    """A group's process: load its loops, run its episodes, send everything back; an error is sent, not raised."""
    try:
        if engine != "python":
            load_compiled(sc, specs, robot, ref)
        conn.send(("loaded",))
        n = len(ref.t)
        for spec in specs:
            sent = [0]

            def step(k: int, sent: list[int] = sent) -> None:
                sent[0] += k
                conn.send(("advance", k))

            cpu = time.thread_time()
            r = run_episode(sc, spec, seed=seed, robot=robot, reference=ref, progress=step, engine=engine)
            cpu = time.thread_time() - cpu
            if n - sent[0] > 0:
                conn.send(("advance", n - sent[0]))
            conn.send(("result", spec.name, r, cpu))
        conn.send(("end",))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back to the run
        with contextlib.suppress(Exception):
            conn.send(error_message(exc))
            conn.close()
        os._exit(1)
    conn.close()
