"""Executors: run a campaign's tasks on local worker processes or on Dask distributed.

Both call ``on_result(task, message, attempts)`` for each finished task and
``on_crash(task, reason, attempts)`` for a task whose workers kept dying: a worker process that
dies mid-task costs that task a retry, and after ``max_attempts`` deaths it is given up.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import wait
from typing import Any

from deltaftc.campaign.worker import run_task
from deltaftc.errors import ConfigError

OnResult = Callable[[dict[str, Any], dict[str, Any], int], None]
OnCrash = Callable[[dict[str, Any], str, int], None]


def _worker_main(conn: Any) -> None:
    """A worker process: run the tasks received on ``conn`` until it is closed or sends None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        out = run_task(task)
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


def run_local(
    payloads: list[dict[str, Any]],
    workers: int,
    max_attempts: int,
    on_result: OnResult,
    on_crash: OnCrash,
) -> None:
    """Worker processes (forkserver or spawn), one episode in flight per worker, so a dead worker
    is charged to exactly the episode it was running; it is replaced and the episode re-queued."""
    if not payloads:
        return
    ctx = _mp_context()
    queue = deque(payloads)
    attempts: dict[int, int] = {}
    pool = [_Worker(ctx) for _ in range(max(1, min(workers, len(payloads))))]
    interrupted = False
    try:
        while queue or any(w.task is not None for w in pool):
            for w in pool:
                if w.task is None and queue:
                    w.task = queue.popleft()
                    attempts[w.task["index"]] = attempts.get(w.task["index"], 0) + 1
                    try:
                        w.conn.send(w.task)
                    except OSError:
                        pass  # the worker is dead: its sentinel says so below
            busy = [w for w in pool if w.task is not None]
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=5.0)
            for w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                task = w.task
                assert task is not None
                msg, eof = None, False
                try:
                    if w.conn.poll():
                        msg = w.conn.recv()
                except (EOFError, OSError):
                    eof = True
                if msg is not None:
                    w.task = None
                    on_result(task, msg, attempts[task["index"]])
                    continue
                if not eof and w.proc.sentinel not in ready:
                    continue
                w.proc.join(timeout=10)
                code = w.proc.exitcode
                w.task = None
                w.stop(kill=True)
                pool[pool.index(w)] = _Worker(ctx)
                n = attempts[task["index"]]
                if n >= max_attempts:
                    on_crash(
                        task, f"worker process died {n} times while running this episode (last exit code {code})", n
                    )
                else:
                    queue.appendleft(task)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        for w in pool:
            w.stop(kill=interrupted or w.task is not None)


def run_dask(
    payloads: list[dict[str, Any]],
    scheduler: str | None,
    client: Any,
    workers: int,
    max_attempts: int,
    key_prefix: str,
    on_result: OnResult,
    on_crash: OnCrash,
) -> None:
    """Dask distributed: `scheduler` is a scheduler address (tcp://HOST:PORT) or "local" (a
    LocalCluster of `workers` processes); or pass a connected `client`.  The scheduler re-runs a
    task whose worker died; after its allowed failures (KilledWorker) the episode is ``crashed``."""
    try:
        import distributed
        from distributed import as_completed
    except ImportError:
        raise ConfigError("--scheduler: Dask distributed is not installed (pip install 'dask[distributed]')") from None
    try:
        from distributed.scheduler import KilledWorker
    except ImportError:  # pragma: no cover
        from distributed import KilledWorker  # type: ignore[no-redef]

    if not payloads:
        return
    own_client = own_cluster = None
    if client is None:
        try:
            if scheduler == "local":
                own_cluster = distributed.LocalCluster(
                    n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
                )
                own_client = client = distributed.Client(own_cluster)
            else:
                own_client = client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler ({exc})") from None
    attempts: dict[int, int] = {}
    futures: dict[str, tuple[Any, dict[str, Any]]] = {}
    ac = as_completed()

    def submit(p: dict[str, Any]) -> None:
        i = p["index"]
        attempts[i] = attempts.get(i, 0) + 1
        f = client.submit(run_task, p, key=f"{key_prefix}-ep{i}-try{attempts[i]}", pure=False, retries=0)
        futures[f.key] = (f, p)
        ac.add(f)

    try:
        for p in payloads:
            submit(p)
        for f in ac:
            _, p = futures.pop(f.key)
            try:
                msg = f.result()
            except KilledWorker as exc:
                on_crash(p, f"dask: the workers running this episode died ({exc})", attempts[p["index"]])
                continue
            except Exception as exc:  # noqa: BLE001 - lost connection, worker-side import error, ...
                if attempts[p["index"]] >= max_attempts:
                    on_crash(p, f"dask: {type(exc).__name__}: {exc}", attempts[p["index"]])
                else:
                    submit(p)
                continue
            finally:
                f.release()
            on_result(p, msg, attempts[p["index"]])
    finally:
        if futures:
            try:
                client.cancel([f for f, _ in futures.values()])
            except Exception:  # noqa: BLE001 - the client may be gone already
                pass
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()


def warm_forkserver() -> None:
    """Start the worker processes' forkserver now (so that no timed run pays for its start)."""
    w = _Worker(_mp_context())
    w.stop()
