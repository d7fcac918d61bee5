"""Executors: run a campaign's tasks on local worker processes or on Dask distributed.

Both call ``on_result(task, message, attempts)`` for each finished task and
``on_crash(task, reason, attempts)`` for a task whose workers kept dying: a worker process that
dies mid-task costs that task a retry, and after ``max_attempts`` deaths it is given up.
"""

from __future__ import annotations

import gc
import logging
import multiprocessing as mp
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any

from deltaftc.campaign.worker import run_task
from deltaftc.errors import ConfigError, EnvironmentFailure

OnResult = Callable[[dict[str, Any], dict[str, Any], int], None]
OnCrash = Callable[[dict[str, Any], str, int], None]


def _worker_main(conn: Any) -> None:
    """A worker process: run the tasks received on ``conn`` until it is closed or sends None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    gc.freeze()  # the imported modules and the loaded loops: never garbage, never scanned again
    first = True
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        out = run_task(task)
        if first:  # and what the first task loaded (caches of the model, the reference, the loops)
            gc.collect()
            gc.freeze()
            first = False
        try:
            conn.send(out)
        except OSError:
            return


def _mp_context() -> Any:
    """The multiprocessing context of the workers: a forkserver that has imported the worker's
    modules (a worker starts in milliseconds), or spawn where there is no forkserver."""
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        try:
            ctx.set_forkserver_preload(
                [
                    "deltaftc.campaign.worker",
                    "deltaftc.engine.episode",
                    "deltaftc.analysis.metrics",
                    "deltaftc.engine._forkserver",
                ]
            )
        except Exception:  # noqa: BLE001 - preloading only saves start-up time
            pass
        return ctx
    return mp.get_context("spawn")


class _Worker:
    """One worker process, its pipe and the task it runs (None: idle)."""

    def __init__(self, ctx: Any):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child,), daemon=True, name="deltaftc-campaign-worker")
        self.proc.start()
        child.close()
        self.task: dict[str, Any] | None = None
        self.deadline = 0.0  # time.monotonic() by which its task must be done

    def stop(self, kill: bool = False) -> None:
        """End the process: ask it to finish (or kill it), then reap it."""
        if self.proc.is_alive():
            if kill:
                self.proc.kill()
            else:
                try:
                    self.conn.send(None)
                except OSError:
                    pass
        self.proc.join(timeout=10 if not kill else 5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def task_timeout(task: dict[str, Any], episode_timeout: float) -> float:
    """Seconds a task may run: ``episode_timeout`` per episode it holds (a batch task holds several)."""
    return episode_timeout * len(task.get("batch", [task]))


@dataclass
class _Tries:
    """How the attempts at one task failed: worker deaths (with the last exit code) and timeouts."""

    deaths: int = 0
    code: int | None = None
    timeouts: int = 0

    def reason(self, limit: float) -> str:
        """The reason of the task's ``crashed`` rows."""
        why = [f"worker process died {self.deaths} times while running this episode (last exit code {self.code})"]
        why = why if self.deaths else []
        if self.timeouts:
            why.append(f"timed out after {limit:g} s {self.timeouts} time(s) (its worker process was killed)")
        return "; ".join(why)


def run_local(
    payloads: list[dict[str, Any]],
    workers: int,
    max_attempts: int,
    episode_timeout: float,
    on_result: OnResult,
    on_crash: OnCrash,
) -> None:
    """Worker processes (forkserver or spawn), one episode in flight per worker, so a dead worker
    is charged to exactly the episode it was running; it is replaced and the episode re-queued.
    A worker whose task runs past `task_timeout` (hung, paused, ...) is killed the same way."""
    if not payloads:
        return
    ctx = _mp_context()
    queue = deque(payloads)
    attempts: dict[int, int] = {}
    tries: dict[int, _Tries] = {}
    pool = [_Worker(ctx) for _ in range(max(1, min(workers, len(payloads))))]
    interrupted = False

    def failed(w: _Worker) -> None:
        """``w`` died or ran over: replace it; re-queue its task or give the task up."""
        task = w.task
        assert task is not None
        w.task = None
        w.stop(kill=True)
        pool[pool.index(w)] = _Worker(ctx)
        n = attempts[task["index"]]
        if n >= max_attempts:
            on_crash(task, tries[task["index"]].reason(task_timeout(task, episode_timeout)), n)
        else:
            queue.appendleft(task)

    def give(w: _Worker) -> None:
        """Send idle worker ``w`` the next queued task, if any."""
        if w.task is not None or not queue:
            return
        w.task = queue.popleft()
        i = w.task["index"]
        attempts[i] = attempts.get(i, 0) + 1
        tries.setdefault(i, _Tries())
        w.deadline = time.monotonic() + task_timeout(w.task, episode_timeout)
        try:
            w.conn.send(w.task)
        except OSError:
            pass  # the worker is dead: its sentinel says so below

    try:
        while queue or any(w.task is not None for w in pool):
            for w in pool:
                give(w)
            busy = [w for w in pool if w.task is not None]
            soonest = min(w.deadline for w in busy) - time.monotonic()
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=min(5.0, max(0.01, soonest)))
            for w in busy:
                task = w.task
                assert task is not None
                if w.conn in ready or w.proc.sentinel in ready:
                    msg, eof = None, False
                    try:
                        if w.conn.poll():
                            msg = w.conn.recv()
                    except (EOFError, OSError):
                        eof = True
                    if msg is not None:
                        w.task = None
                        give(w)  # first: the worker runs its next task while this one is recorded
                        on_result(task, msg, attempts[task["index"]])
                        continue
                    if eof or w.proc.sentinel in ready:
                        w.proc.join(timeout=10)
                        t = tries[task["index"]]
                        t.deaths, t.code = t.deaths + 1, w.proc.exitcode
                        failed(w)
                        continue
                if time.monotonic() >= w.deadline and not w.conn.poll():
                    tries[task["index"]].timeouts += 1
                    failed(w)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        for w in pool:
            w.stop(kill=interrupted or w.task is not None)


PROBE_EVERY_S = 2.0  # how often the driver asks the Dask scheduler for its workers (a liveness probe)
PROBE_TIMEOUT_S = 5.0  # how long one probe waits for the answer
SCHEDULER_LOST_S = 20.0  # no answer for this long (or no connection): the scheduler is lost


class SchedulerLostError(EnvironmentFailure):
    """The Dask scheduler stopped answering; the finished episodes are saved (``--resume`` finishes)."""


@contextmanager
def _quiet_loggers(names: tuple[str, ...], quiet: bool) -> Iterator[None]:
    """With ``quiet``, silence the loggers ``names`` (a client closing without its scheduler logs
    tracebacks: the campaign reports the loss in one line)."""
    logs = [logging.getLogger(n) for n in names]
    levels = [log.level for log in logs]
    if quiet:
        for log in logs:
            log.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for log, level in zip(logs, levels, strict=True):
            log.setLevel(level)


def _connect(scheduler: str | None, workers: int) -> tuple[Any, Any]:
    """A client (and the LocalCluster it owns, for ``scheduler == "local"``)."""
    import distributed

    try:
        if scheduler == "local":
            cluster = distributed.LocalCluster(
                n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
            )
            return distributed.Client(cluster), cluster
        # (the client gives up reconnecting later than `run_dask` declares the scheduler lost)
        return distributed.Client(scheduler, timeout=f"{2 * SCHEDULER_LOST_S:g}s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None


def _drop_holder(client: Any, key: str) -> None:
    """Best effort: remove from the cluster the worker that runs task ``key`` (a hung or paused
    worker would otherwise be handed the next try).  ``drop`` runs on the scheduler; being local,
    it is pickled by value (the scheduler needs no deltaftc)."""

    async def drop(key: str, dask_scheduler: Any = None) -> None:
        ts = dask_scheduler.tasks.get(key)
        if ts is not None and ts.processing_on is not None:
            await dask_scheduler.remove_worker(
                address=ts.processing_on.address, stimulus_id="deltaftc-episode-timeout", close=True
            )

    try:
        client.run_on_scheduler(drop, key, callback_timeout=PROBE_TIMEOUT_S)
    except Exception:  # noqa: BLE001 - the timeout stands either way
        pass


def run_dask(
    payloads: list[dict[str, Any]],
    scheduler: str | None,
    client: Any,
    workers: int,
    max_attempts: int,
    episode_timeout: float,
    key_prefix: str,
    on_result: OnResult,
    on_crash: OnCrash,
) -> None:
    """Dask distributed: `scheduler` is a scheduler address (tcp://HOST:PORT) or "local" (a
    LocalCluster of `workers` processes); or pass a connected `client`.  The scheduler re-runs a
    task whose worker died; after its allowed failures (KilledWorker) the episode is ``crashed``.

    At most one task per worker thread is in flight, so that a task runs from its submission on: one
    that runs past `task_timeout` is cancelled, its worker removed from the cluster, and the task
    submitted again (after `max_attempts` tries it is ``crashed``).  The scheduler is probed every `PROBE_EVERY_S`; after `SCHEDULER_LOST_S` without an
    answer `SchedulerLostError` is raised (the tasks lost with a scheduler are not charged)."""
    try:
        from distributed import KilledWorker
    except ImportError:
        raise ConfigError("--scheduler: Dask distributed is not installed (pip install 'dask[distributed]')") from None

    if not payloads:
        return
    own_client = own_cluster = None
    if client is None:
        client, own_cluster = _connect(scheduler, workers)
        own_client = client
    where = scheduler if scheduler not in (None, "local") else getattr(client.scheduler, "address", "?")
    queue = deque(payloads)
    attempts: dict[int, int] = {}
    timeouts: dict[int, int] = {}
    submitted = 0
    running: dict[str, tuple[Any, dict[str, Any], float]] = {}  # key -> (future, task, deadline)
    slots, last_ok, next_probe = 1, time.monotonic(), 0.0

    def retry_or_give_up(p: dict[str, Any], why: str) -> None:
        if attempts[p["index"]] >= max_attempts:
            on_crash(p, why, attempts[p["index"]])
        else:
            queue.appendleft(p)

    try:
        while queue or running:
            now = time.monotonic()
            if now >= next_probe:
                next_probe = now + PROBE_EVERY_S
                try:
                    threads = sum(client.nthreads(callback_timeout=PROBE_TIMEOUT_S).values())
                    last_ok, slots = time.monotonic(), max(1, threads)
                    if threads == 0:  # no worker: nothing runs, no clock ticks
                        running = {
                            k: (f, p, now + task_timeout(p, episode_timeout)) for k, (f, p, _) in running.items()
                        }
                except Exception:  # noqa: BLE001 - no answer: the scheduler is busy, gone or unreachable
                    pass
            connected = client.status == "running"
            if time.monotonic() - last_ok > SCHEDULER_LOST_S:
                raise SchedulerLostError(
                    f"lost the Dask scheduler {where}: no answer for {SCHEDULER_LOST_S:g} s; "
                    "the finished episodes are saved, finish with --resume"
                )
            while connected and queue and len(running) < slots:
                p = queue.popleft()
                attempts[p["index"]] = attempts.get(p["index"], 0) + 1
                submitted += 1
                f = client.submit(run_task, p, key=f"{key_prefix}-ep{p['index']}-s{submitted}", pure=False, retries=0)
                running[f.key] = (f, p, time.monotonic() + task_timeout(p, episode_timeout))
            if not running:
                time.sleep(0.2)
                continue
            if not any(f.done() for f, _, _ in running.values()):
                time.sleep(0.1)
            for key, (f, p, deadline) in list(running.items()):
                if f.done():
                    del running[key]
                    if f.status == "cancelled":
                        if client.status == "running":
                            retry_or_give_up(p, "dask: the task was cancelled")
                        else:  # lost with the scheduler: not the episode's fault
                            attempts[p["index"]] -= 1
                            queue.appendleft(p)
                        continue
                    try:
                        msg = f.result()
                    except KilledWorker as exc:
                        on_crash(p, f"dask: the workers running this episode died ({exc})", attempts[p["index"]])
                        continue
                    except Exception as exc:  # noqa: BLE001 - lost connection, worker-side import error, ...
                        retry_or_give_up(p, f"dask: {type(exc).__name__}: {exc}")
                        continue
                    finally:
                        f.release()
                    on_result(p, msg, attempts[p["index"]])
                elif time.monotonic() >= deadline and client.status == "running":
                    del running[key]
                    _drop_holder(client, key)
                    f.cancel()
                    timeouts[p["index"]] = timeouts.get(p["index"], 0) + 1
                    limit = task_timeout(p, episode_timeout)
                    retry_or_give_up(p, f"dask: timed out after {limit:g} s {timeouts[p['index']]} time(s)")
    finally:
        if running and client.status == "running":
            try:
                client.cancel([f for f, _, _ in running.values()])
            except Exception:  # noqa: BLE001 - the client may be gone already
                pass
        if own_client is not None:
            with _quiet_loggers(("distributed", "distributed.client"), client.status != "running"):
                own_client.close(timeout=PROBE_TIMEOUT_S)
        if own_cluster is not None:
            own_cluster.close()


def warm_forkserver() -> None:
    """Start the worker processes' forkserver now (so that no timed run pays for its start)."""
    w = _Worker(_mp_context())
    w.stop()
