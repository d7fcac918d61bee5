"""The `deltaftc` command line.  Each sub-command lives in its own module, which provides
``add_arguments(parser)`` and ``run(args) -> int``; this file only dispatches.

Exit codes: 0 ok; 1 an episode diverged (the command says which); 2 bad input -- a `DeltaFTCError`,
printed as one line of at most 300 characters with control characters escaped; 3 an internal error --
one line naming the crash report file that holds the traceback; 120 standard output could not be
written (a pipe whose reader is gone: ``deltaftc scenarios | head -1``).  Never a raw traceback on
stderr.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import os
import stat
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from deltaftc import __version__
from deltaftc.errors import DeltaFTCError, EnvironmentFailure
from deltaftc.streams import flush_standard_streams

EXIT_OK, EXIT_DIVERGED, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
MAX_MESSAGE = 300  # characters of an error line

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "validate": (
        "deltaftc.cli.validate",
        "headless plant-mismatch validation of the MuJoCo plant vs the analytical model",
    ),
    "run": ("deltaftc.cli.run", "run a fault episode (default: the paper's scenario) for each controller"),
    "plan": ("deltaftc.cli.plan", "plan an obstacle-avoiding path (paper §7) and check its feasibility"),
    "render": ("deltaftc.cli.render", "render offscreen MP4 videos of fault episodes"),
    "view": ("deltaftc.cli.view", "open a rerun recording (.rrd) in the viewer"),
    "campaign": ("deltaftc.cli.campaign", "Monte Carlo fault campaigns"),
    "envelope": (
        "deltaftc.cli.envelope",
        "per controller, the largest fault (and fastest growth) that still meets the success criterion",
    ),
    "tune": (
        "deltaftc.cli.tune",
        "measure each controller's closed-loop bandwidth on the plant and solve its gains for a target bandwidth",
    ),
    "compare": (
        "deltaftc.cli.compare",
        "effort-performance fronts: each controller over a range of gain scales, with front verdicts",
    ),
    "scenarios": ("deltaftc.cli.scenarios", "list the built-in scenarios and campaign specs"),
    "dataset": ("deltaftc.cli.dataset", "export a campaign's episodes as a labelled Parquet dataset for diagnosis"),
    "bench": ("deltaftc.cli.bench", "benchmark the closed loop against the bare MuJoCo step"),
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the command named in ``argv`` is imported (the others are listed by their help)."""
    parser = argparse.ArgumentParser(
        prog="deltaftc",
        description="deltaftc: MuJoCo testbed for active fault-tolerant control of a 3[P2(US)] delta robot.",
        epilog="`deltaftc COMMAND --help` for a command's options; README.md for the whole story. "
        "Exit codes: 0 ok, 1 an episode diverged, 2 bad input, 3 internal error.",
    )
    parser.add_argument("--version", action="version", version=f"deltaftc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = next((a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")), None)
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == wanted:
            mod = importlib.import_module(modname)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` as one printable line of at most ``limit`` characters (control characters escaped)."""
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in " ".join(str(text).split("\n")))
    return out if len(out) <= limit else out[: limit - 1] + "…"


def crash_report(command: str, exc: BaseException) -> Path:
    """Write the traceback of an internal error to a file and return its path."""
    folder = Path(tempfile.gettempdir()) / "deltaftc-crash"
    folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f"{command}-{time.strftime('%Y%m%d-%H%M%S')}-", suffix=".txt", dir=folder)
    with os.fdopen(fd, "w") as f:
        f.write(f"deltaftc {__version__} {command}: {sys.argv!r}\n\n")
        f.write("".join(traceback.format_exception(exc)))
    return Path(name)


EXIT_STDOUT_FAILED = 120  # Python's own exit status when flushing the standard streams fails at exit


def _stdout_broken() -> bool:
    """Whether standard output is a pipe (a broken pipe there is `deltaftc ... | head`: the reader
    has what it wanted); if so it is pointed at the null device, so that nothing more fails on it."""
    try:
        fd = sys.stdout.fileno()
        if not stat.S_ISFIFO(os.fstat(fd).st_mode):
            return False
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except (OSError, AttributeError, ValueError):
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 1 diverged, 2 bad input, 3 internal error or a
    failed execution environment)."""
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    prefix = f"deltaftc {args.command}"
    try:
        return int(args._run(args) or 0)
    except DeltaFTCError as exc:
        print(one_line(f"{prefix}: error: {exc}"), file=sys.stderr)
        return EXIT_BAD_INPUT
    except EnvironmentFailure as exc:  # not the input, not the code: one line, resumable
        print(one_line(f"{prefix}: stopped: {exc}"), file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an internal error: one line and a crash report, never a raw traceback
        if isinstance(exc, BrokenPipeError) and _stdout_broken():  # `deltaftc ... | head`
            return EXIT_STDOUT_FAILED
        try:
            where = f"crash report: {crash_report(args.command, exc)}"
        except OSError as io:
            where = f"no crash report: {io.strerror}"
        what = one_line(f"{prefix}: internal error: {type(exc).__name__}: {exc}", MAX_MESSAGE - len(where) - 3)
        print(f"{what} ({where})", file=sys.stderr)
        return EXIT_INTERNAL


def entry() -> None:
    """The console command (``deltaftc``, ``python -m deltaftc``): `main`, then the process ends at
    once.  Every output is complete (closed, or committed by `deltaftc.viz.outdir`) before `main`
    returns; here the threads that are not daemons are waited for, the exit handlers run
    (multiprocessing's clean-up of its temporary folder, logging's flush) and the standard streams
    are flushed, and only the interpreter's teardown is skipped: 0.3-0.8 s of freeing the modules
    of numba, scipy, matplotlib and rerun, one by one."""
    rc = main()
    for t in threading.enumerate():
        if t is not threading.main_thread() and not t.daemon:
            t.join()
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_exit_handlers is not None:
        run_exit_handlers()
    if not flush_standard_streams() and rc == 0:
        rc = EXIT_STDOUT_FAILED
    os._exit(rc)


if __name__ == "__main__":
    entry()
