"""Running a campaign end to end: validate every drawn episode, run them on an executor, write
each finished episode's part, then consolidate the results, the summary and the figures.

Outputs in DIR:

    campaign.json                 the spec as resolved, its digest (checked by ``resume``)
    parts/episode-NNNNNN.parquet  one part per finished episode, written atomically
    rejected/                     parts that did not verify (another campaign's, corrupt, misnamed)
    results.parquet               all rows (one per episode x controller), at the end
    summary.json, summary.md      per controller: success rate, criteria quantiles, detection, ...
    figures/*.png                 box plots of the criteria, CDF of the detection delay

Reliability: a worker process that dies mid-episode costs that episode a retry (after
`max_attempts` deaths it is recorded as ``crashed``); an episode that raises is recorded as
``error`` and one whose plant diverges as ``diverged``, with the reason; the campaign goes
on.  An episode that runs longer than the spec's ``timeout_s`` has its worker killed, which counts
as an attempt like a death.  ``resume`` runs only the episodes that have no verified part yet: every part is
checked (its campaign digest, its episode index and its checksum) on resume and again before
the merge, and one that fails is named on stderr, moved to DIR/rejected and its episode re-run.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from tqdm import tqdm

from deltaftc.campaign.draws import episode_payloads
from deltaftc.campaign.envelope_report import envelope_summary
from deltaftc.campaign.executors import run_dask, run_local, warm_forkserver
from deltaftc.campaign.plots import write_figures
from deltaftc.campaign.spec import CampaignSpec, json_default, load_campaign
from deltaftc.campaign.store import PartScan, ResultStore, comparable, read_results, rows_table
from deltaftc.campaign.summary import is_success, summarize, summary_markdown
from deltaftc.campaign.worker import batch_tasks, batch_unsupported_reason, fail_row
from deltaftc.errors import ConfigError


@dataclass
class CampaignOutcome:
    """What `run_campaign` did: where, how many episodes it ran and skipped, and what it wrote."""

    out: Path
    spec: CampaignSpec
    ran: int  # episodes run in this call
    skipped: int  # episodes already in DIR (resume)
    summary: dict[str, Any] | None
    results_path: Path | None
    figures: list[Path] = field(default_factory=list)
    wall_s: float = 0.0


def _check_dir(out: Path, spec: CampaignSpec, resume: bool, overwrite: bool) -> None:
    """Refuse an ``out`` that holds another campaign (``resume``: its campaign.json names another
    digest) or results that neither ``resume`` nor ``overwrite`` allows to touch; reads only."""
    meta = out / "campaign.json"
    if resume:
        if meta.exists():
            try:
                old = json.loads(meta.read_text())
            except json.JSONDecodeError:
                old = {}
            if old.get("digest") != spec.digest:
                raise ConfigError(
                    f"--resume: {out} holds campaign {old.get('name')!r} with digest {old.get('digest')} but "
                    f"{spec.source} now gives digest {spec.digest} (spec or scenario changed); "
                    "use the same spec, another --out, or --overwrite"
                )
        return
    have = ResultStore(out, spec.digest).part_files()
    if have and not overwrite:  # (a campaign.json without parts is a run that stopped before its first episode)
        raise ConfigError(
            f"--out {out} already holds a campaign ({len(have)} episode parts written); "
            "pass --resume to finish it, --overwrite to start again, or choose another --out"
        )


def _prepare_dir(out: Path, spec: CampaignSpec, resume: bool, bad: dict[Path, str]) -> ResultStore:
    """Clear ``out`` (unless ``resume``), move the ``bad`` parts aside and write its campaign.json."""
    store = ResultStore(out, spec.digest)
    if not resume:
        for p in store.part_files():
            p.unlink()
        for name in ("results.parquet", "summary.json", "summary.md", "campaign.json"):
            (out / name).unlink(missing_ok=True)
    try:
        store.parts.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot create directory ({exc.strerror})") from None
    store.clean_tmp()
    store.reject(bad, sys.stderr)
    (out / "campaign.json").write_text(json.dumps(spec.doc(), indent=2, default=json_default) + "\n")
    return store


def _write_outputs(
    out: Path, spec: CampaignSpec, parts: PartScan, figures: bool, envelope: Path | None = None
) -> tuple[dict[str, Any] | None, Path | None, list[Path]]:
    """results.parquet (with `success`), summary.json/.md and the figures from the verified parts."""
    rows = [r for i in sorted(parts.rows) for r in parts.rows[i]]
    if not rows:
        return None, None, []
    order = {c: i for i, c in enumerate(spec.controllers)}
    rows.sort(key=lambda r: (r["episode"], order.get(r["controller"], 99)))
    for r in rows:
        r["success"] = is_success(r, spec.success)
    tbl = rows_table(rows)
    res = out / "results.parquet"
    tmp = out / ".results.parquet.tmp"
    pq.write_table(tbl, tmp)
    os.replace(tmp, res)
    doc = summarize(rows, spec)
    if envelope is not None:
        doc["envelope"] = envelope_summary(envelope, spec)
    figs = write_figures(rows, doc, out) if figures else []
    (out / "summary.json").write_text(json.dumps(doc, indent=2, default=json_default) + "\n")
    (out / "summary.md").write_text(summary_markdown(doc, figs))
    return doc, res, figs


def finalize(
    out: Path, spec: CampaignSpec, figures: bool = True, envelope: Path | None = None
) -> tuple[dict[str, Any] | None, Path | None, list[Path]]:
    """Verify the parts and consolidate them into results.parquet (with `success`), summary.json/.md
    and figures; a part that does not verify is named on stderr, moved to DIR/rejected and not merged."""
    store = ResultStore(out, spec.digest)
    parts = store.scan(spec.episodes)
    store.reject(parts.bad, sys.stderr, rerun=False)
    return _write_outputs(Path(out), spec, parts, figures, envelope)


def run_campaign(
    spec: CampaignSpec | str | Path,
    out: str | Path,
    workers: int = 1,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    overwrite: bool = False,
    quiet: bool = True,
    figures: bool = True,
    batch: int = 1,
    envelope: str | Path | None = None,
) -> CampaignOutcome:
    """Run (or finish, with `resume`) a campaign into `out`; see the module docstring.

    workers: local worker processes; scheduler: run on Dask distributed instead, at a scheduler
    address (tcp://HOST:PORT) or "local" (a LocalCluster of `workers` processes), or pass a
    connected Dask `client`.  overwrite: discard the results already in `out`.  quiet: no
    progress bar.  figures: write the PNG figures.  envelope: an envelope.json (`deltaftc envelope`)
    whose tables the summary includes (checked before anything runs).

    batch: > 1 steps up to that many episodes together in each worker (`deltaftc.engine.batch`), with
    results equal to the one-at-a-time run (but ``wall_time_s``); a campaign whose scenario batch
    mode does not support runs one episode at a time (a note on stderr says why)."""
    if not isinstance(spec, CampaignSpec):
        spec = load_campaign(spec)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if batch < 1:
        raise ConfigError(f"--batch must be >= 1, got {batch}")
    out = Path(out)
    envelope = None if envelope is None else Path(envelope)
    if envelope is not None:
        envelope_summary(envelope, spec)  # a bad file is refused before anything runs
    wall0 = time.perf_counter()
    _check_dir(out, spec, resume, overwrite)
    found = ResultStore(out, spec.digest).scan(spec.episodes) if resume else PartScan({}, {})
    done = set(found.rows)
    todo = [i for i in range(spec.episodes) if i not in done]
    payloads = episode_payloads(spec, todo)  # every drawn episode is validated before anything is written
    store = _prepare_dir(out, spec, resume, found.bad)
    if batch > 1:
        why = batch_unsupported_reason(payloads)
        if why is not None:
            print(
                f"campaign {spec.name}: batch mode not available ({why}); running one episode at a time",
                file=sys.stderr,
            )
            batch = 1

    tty = sys.stderr.isatty()
    failed = 0
    bar = tqdm(
        total=spec.episodes,
        initial=len(done),
        unit="ep",
        desc=f"campaign {spec.name}",
        disable=quiet,
        file=sys.stderr,
        mininterval=0.2 if tty else 10.0,
        dynamic_ncols=True,
    )
    bar.set_postfix(failed=0)
    seen: set[int] = set()

    def record(p: dict[str, Any], rows: list[dict[str, Any]], worker: str | None, attempts: int) -> None:
        nonlocal failed
        i = p["index"]
        if i in seen:
            return
        seen.add(i)
        full = [
            {"campaign": spec.name, "episode": i, "attempts": attempts, **p["columns"], **r, "worker": worker}
            for r in rows
        ]
        store.write_part(i, full)
        if any(r["status"] != "ok" for r in rows):
            failed += 1
        bar.update(1)
        bar.set_postfix(failed=failed)

    def on_result(p: dict[str, Any], msg: dict[str, Any], attempts: int) -> None:
        if "batch" in p:
            for q, m in zip(p["batch"], msg["results"], strict=True):
                record(q, m["rows"], m.get("worker"), attempts)
            return
        record(p, msg["rows"], msg.get("worker"), attempts)

    def on_crash(p: dict[str, Any], reason: str, attempts: int) -> None:
        for q in p.get("batch", [p]):
            record(q, [fail_row(c, "crashed", reason) for c in q["controllers"]], None, attempts)

    def execute(todo_payloads: list[dict[str, Any]]) -> None:
        tasks = batch_tasks(todo_payloads, batch, workers)
        if scheduler is not None or client is not None:
            run_dask(
                tasks,
                scheduler,
                client,
                workers,
                spec.max_attempts,
                spec.timeout_s,
                f"deltaftc-{spec.digest}",
                on_result,
                on_crash,
            )
        else:
            run_local(tasks, workers, spec.max_attempts, spec.timeout_s, on_result, on_crash)

    try:
        execute(payloads)
        parts = store.scan(spec.episodes)
        if parts.bad:  # a part spoilt while the campaign ran: never merged, its episode runs again
            store.reject(parts.bad, sys.stderr)
            again = [i for i in range(spec.episodes) if i not in parts.rows]
            seen.difference_update(again)
            execute(episode_payloads(spec, again))
            parts = store.scan(spec.episodes)
            store.reject(parts.bad, sys.stderr, rerun=False)
    finally:
        bar.close()
    doc, res, figs = _write_outputs(out, spec, parts, figures, envelope)
    return CampaignOutcome(out, spec, len(todo), len(done), doc, res, figs, time.perf_counter() - wall0)


def measure_speedup(
    spec_path_or_obj: CampaignSpec | str | Path,
    n_episodes: int = 4,
    workers: tuple[int, ...] = (1, 2),
    repeats: int = 1,
) -> dict[str, Any]:
    """Time the same first `n_episodes` episodes with 1 and 2 local workers.

    Each timing is the wall clock of a whole `run_campaign` call (worker start-up, episodes,
    parquet and summary; no figures); the forkserver is warmed first so that no run pays for its
    start.  With `repeats` > 1 the runs alternate (1, 2, 2, 1, ...) and the fastest of each is
    kept, which damps a load that changes during the measurement.  Returns the timings (all of
    them in ``runs``), ``speedup`` = t(1 worker) / t(2 workers), whether every run gave identical
    results, and the load average before and after: on a shared machine the numbers are noisy.
    """
    spec = spec_path_or_obj if isinstance(spec_path_or_obj, CampaignSpec) else load_campaign(spec_path_or_obj)
    spec = spec.with_episodes(n_episodes)
    warm_forkserver()
    res: dict[str, Any] = {
        "n_episodes": n_episodes,
        "controllers": list(spec.controllers),
        "duration_s": spec.duration,
        "cpu_count": os.cpu_count(),
        "load_avg_before": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "runs": [],
    }
    order: list[int] = []
    for k in range(max(1, repeats)):
        order += list(workers) if k % 2 == 0 else list(reversed(workers))
    tables = []
    with tempfile.TemporaryDirectory(prefix="deltaftc-speedup-") as tmp:
        for j, w in enumerate(order):
            t0 = time.perf_counter()
            o = run_campaign(spec, Path(tmp) / f"run{j}-w{w}", workers=w, quiet=True, figures=False)
            wall = time.perf_counter() - t0
            rows = read_results(o.out)
            res["runs"].append(
                {
                    "workers": w,
                    "wall_s": wall,
                    "episode_wall_sum_s": float(sum(r.get("wall_time_s") or 0.0 for r in rows)),
                    "episodes": len(rows),
                }
            )
            tables.append(comparable(rows))
    for w in workers:
        res[f"workers_{w}_s"] = min(r["wall_s"] for r in res["runs"] if r["workers"] == w)
    res["load_avg_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    if 1 in workers and 2 in workers:
        res["speedup"] = res["workers_1_s"] / res["workers_2_s"]
    res["identical"] = all(t == tables[0] for t in tables)
    return res
