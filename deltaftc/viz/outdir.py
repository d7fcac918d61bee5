"""Output folders that are complete or absent: what `deltaftc run`, `render`, `plan` and `validate`
write, and the rule they follow.

The rule.  A command never writes into its output folder DIR.  It writes into a *staging* folder
next to it, ``DIR.partial-<pid>``, made (with a probe file written and removed) before any long
work, so that an unwritable ``--out`` is a one-line error before anything is simulated.  When
the command has written everything, `Stage.commit`:

1. carries over, as hard links (copies where links are refused), the entries of a previous
   output in DIR that this command does not write (`OUTPUT_NAMES`: `deltaftc render` into a run
   folder keeps the run's episodes, metrics and figures; a run drops the videos of an earlier
   run, since it writes ``videos/`` itself or not at all);
2. writes ``manifest.json`` (`MANIFEST`): every file's path, size and sha256, the status
   ``"complete"``, the command and its arguments, the deltaftc version and the times, and under
   ``"earlier"`` the folder's earlier commands where files were carried over; every file is
   fsync'ed first;
3. swaps the staging folder into place: DIR is renamed to ``DIR.old-<pid>``, the staging folder
   to DIR, and the old folder is removed; if the second rename fails, the first is undone.

If the command fails -- any exception, a full disk (ENOSPC) while the figures are drawn as much
as a bad input found late, or Ctrl-C -- the staging folder is removed and a previous complete
output in DIR stays as it was, byte for byte.  Where there was none (no DIR, an empty one, or one
holding only a failed manifest), DIR then holds a single ``manifest.json`` with the status
``"failed"`` and the error: never a partial result that looks valid.  A process killed outright
(SIGKILL, power loss) leaves DIR as it was and a stale ``DIR.partial-<pid>``, which the next
command with that process id removes.

An existing DIR must be a deltaftc output: empty, holding a ``manifest.json``, or (folders
written before manifests existed) holding only entries of `OUTPUT_NAMES`; anything else --
``--out .`` in a source tree, say -- is refused before any work, as are a DIR that cannot be
written and one that is, or holds, the working directory (the swap would leave the shell in a
removed folder).

`write_atomic` is the same promise for one file: a temporary name in the same folder, flushed
and fsync'ed, then renamed over the target.  The module uses the standard library and
`deltaftc.errors` only.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import secrets
import shutil
import sys
import time
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deltaftc.errors import ConfigError

MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1

# command -> the top-level entries of DIR it writes (and so replaces); the others are carried over
OUTPUT_NAMES: dict[str, tuple[str, ...]] = {
    "run": (
        "metrics.json",
        "timeseries",
        "episodes",
        "figures",
        "report.md",
        "report.html",
        "recording.rrd",
        "videos",
        "MUJOCO_LOG.TXT",
    ),
    "render": ("videos",),
    "plan": ("plan.png", "plan.json"),
    "validate": ("validation.json", "validation.png", "MUJOCO_LOG.TXT"),
    "envelope": ("envelope.json", "envelope.md", "envelope.png"),
    "tune": ("tune.json", "tune.md"),
    "compare": ("compare.json", "compare.md", "fronts.png"),
}
_ABOUT_KEYS = ("command", "arguments", "deltaftc_version", "finished")
_KNOWN = frozenset(n for names in OUTPUT_NAMES.values() for n in names) | {MANIFEST}


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write `data` to `path` so that a reader sees the old file or the whole new one, never a
    part: a temporary file in the same folder (mode 0o666 less the umask), flushed and fsync'ed,
    renamed over `path`."""
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else data
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def command_about(args: argparse.Namespace, version: str) -> dict[str, Any]:
    """What a manifest says about the command that wrote the folder: ``deltaftc <command>``, its
    parsed arguments, the process's argv and the deltaftc version."""
    arguments = {
        k: v if v is None or isinstance(v, bool | int | float | str) else str(v)
        for k, v in vars(args).items()
        if not k.startswith("_") and k != "command"
    }
    return {
        "command": f"deltaftc {args.command}",
        "arguments": arguments,
        "argv": list(sys.argv),
        "deltaftc_version": version,
    }


@dataclass
class Stage:
    """A staged output folder (see the module's rule): write into `path`, then `commit`, or
    `abandon` on failure.  `staged_output` does both around a block."""

    target: Path  # DIR, resolved
    path: Path  # the staging folder everything is written into
    replaces: tuple[str, ...]  # the top-level entries this command writes
    previous: str  # what DIR held: "none" (absent, empty or a failed manifest), "output"
    manifest: bool = True
    about: Mapping[str, Any] = field(default_factory=dict)
    started: str = field(default_factory=lambda: _now())  # ISO 8601, local time

    def commit(self) -> None:
        """Carry over the previous output's other entries, write the manifest, swap into place."""
        earlier = self._carry_over() if self.previous == "output" else []
        files = _files(self.path)
        if self.manifest:
            doc = self._doc("complete", files=files, **({"earlier": earlier} if earlier else {}))
            write_atomic(self.path / MANIFEST, json.dumps(doc, indent=1) + "\n")
        for d in {self.path, *(self.path / Path(f["path"]).parent for f in files)}:
            _fsync_dir(d)
        aside = self.target.with_name(f"{self.target.name}.old-{os.getpid()}")
        moved = False
        if self.target.exists():
            os.rename(self.target, aside)
            moved = True
        try:
            os.rename(self.path, self.target)
        except BaseException:
            if moved:
                os.rename(aside, self.target)
            raise
        _fsync_dir(self.target.parent)
        if moved:
            shutil.rmtree(aside, ignore_errors=True)

    def abandon(self, exc: BaseException) -> None:
        """Remove the staging folder; where DIR held no output, leave in it a failed manifest
        naming `exc` (best effort: a disk too full even for that leaves DIR as it was)."""
        shutil.rmtree(self.path, ignore_errors=True)
        if not self.manifest or self.previous == "output":
            return
        with contextlib.suppress(OSError):
            self.target.mkdir(exist_ok=True)
            (self.target / MANIFEST).unlink(missing_ok=True)
            if not any(self.target.iterdir()):
                error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                doc = self._doc("failed", error=error)
                write_atomic(self.target / MANIFEST, json.dumps(doc, indent=1) + "\n")

    def _doc(self, status: str, **extra: Any) -> dict[str, Any]:
        return {
            "format": MANIFEST_FORMAT,
            "status": status,
            **extra,
            **self.about,
            "started": self.started,
            "finished": _now(),
        }

    def _carry_over(self) -> list[dict[str, Any]]:
        """Link the previous output's entries this command does not write into the staging
        folder; the earlier commands they come from (as their manifests say), oldest first."""
        carried = False
        for entry in sorted(self.target.iterdir()):
            if entry.name in self.replaces or entry.name == MANIFEST or (self.path / entry.name).exists():
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.copytree(entry, self.path / entry.name, symlinks=True, copy_function=_link_or_copy)
            else:
                _link_or_copy(str(entry), str(self.path / entry.name))
            carried = True
        before = read_manifest(self.target) or {}
        if not carried or "command" not in before:
            return []
        return [*before.get("earlier", []), {k: before[k] for k in _ABOUT_KEYS if k in before}]


def check_out(out: Path | str) -> str:
    """The checks of `open_stage` that create nothing (for a command whose short work comes first):
    ConfigError naming `out` when it exists and is no deltaftc output, or it or the nearest
    existing folder above it is no writable directory.  What DIR holds: "none" or "output"."""
    shown, target = str(out), Path(out).resolve()
    with contextlib.suppress(OSError):
        here = Path.cwd().resolve()
        if target == here or target in here.parents:
            raise ConfigError(
                f"--out {shown}: holds the working directory, which replacing the folder would pull away; "
                "run from outside it or name another --out"
            )
    previous = _previous(target, shown)
    above = target.parent
    while not above.exists() and above.parent != above:
        above = above.parent
    if not above.is_dir():
        raise ConfigError(f"--out {shown}: {above} is not a directory")
    if not os.access(above, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {shown}: {above} is not writable")
    return previous


def open_stage(
    out: Path | str, command: str, about: Mapping[str, Any] | None = None, *, manifest: bool = True
) -> Stage:
    """`check_out`, then make the staging folder next to `out` (and its parent) and write a probe
    file in it; ConfigError naming `out` where that fails.  `command`: a key of `OUTPUT_NAMES`;
    `manifest`: False for a command whose folder holds just its files (`deltaftc validate`),
    which then on failure writes nothing at all."""
    previous = check_out(out)
    shown, target = str(out), Path(out).resolve()
    path = target.with_name(f"{target.name}.partial-{os.getpid()}")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():  # left by a killed process that had this id
            shutil.rmtree(path)
        path.mkdir()
        write_atomic(path / ".probe", b"deltaftc\n")
        (path / ".probe").unlink()
    except OSError as exc:
        shutil.rmtree(path, ignore_errors=True)
        raise ConfigError(f"--out {shown}: cannot write in {target.parent} ({_why(exc)})") from None
    return Stage(target, path, OUTPUT_NAMES[command], previous, manifest, dict(about or {}))


@contextlib.contextmanager
def staged_output(
    out: Path | str, command: str, about: Mapping[str, Any] | None = None, *, manifest: bool = True
) -> Iterator[Stage]:
    """`open_stage`, then the block writes into ``stage.path``; committed when the block ends,
    abandoned (and the exception re-raised) when it raises or the commit fails."""
    stage = open_stage(out, command, about, manifest=manifest)
    try:
        yield stage
        stage.commit()
    except BaseException as exc:
        stage.abandon(exc)
        raise


def read_manifest(d: Path) -> dict[str, Any] | None:
    """DIR/manifest.json, or None where there is none or it cannot be read."""
    try:
        doc = json.loads((Path(d) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def sha256_of(path: Path) -> str:
    """The hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _previous(target: Path, shown: str) -> str:
    """What DIR holds ("none" or "output"); ConfigError where it must not be touched."""
    if not target.exists():
        return "none"
    if not target.is_dir():
        raise ConfigError(f"--out {shown}: exists and is not a directory")
    if not os.access(target, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {shown}: the directory is not writable")
    names = {p.name for p in target.iterdir()}
    doc = read_manifest(target)
    if not names or (names == {MANIFEST} and doc is not None and doc.get("status") == "failed"):
        return "none"
    if MANIFEST in names or names <= _KNOWN:
        return "output"
    raise ConfigError(
        f"--out {shown}: a directory that is not a deltaftc output (no {MANIFEST}; holds {sorted(names)[:3]}); "
        "name a new or empty one"
    )


def _files(root: Path) -> list[dict[str, Any]]:
    """Every file under `root` (but the manifest), sorted: relative path, size, sha256; each fsync'ed
    (on a few threads: hashing and syncing release the GIL, and a run writes tens of MB)."""
    paths = [p for p in sorted(root.rglob("*")) if p.is_file() and not p.is_symlink() and p != root / MANIFEST]

    def one(p: Path) -> dict[str, Any]:
        with open(p, "rb") as f:
            os.fsync(f.fileno())
        return {"path": p.relative_to(root).as_posix(), "size": p.stat().st_size, "sha256": sha256_of(p)}

    if len(paths) < 4:
        return [one(p) for p in paths]
    with ThreadPoolExecutor(max_workers=min(4, len(paths))) as pool:
        return list(pool.map(one, paths))


def _link_or_copy(src: str, dst: str) -> None:
    """A hard link where the file system allows one, else a copy."""
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


def _fsync_dir(d: Path) -> None:
    """fsync a folder (its entries survive a power loss); a no-op where folders cannot be opened."""
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")
