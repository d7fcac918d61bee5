"""Opening a recording: the rerun viewer that ships with rerun-sdk, and a check that a file is one."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from deltaftc.errors import ConfigError


def rerun_command() -> list[str]:
    """The rerun viewer that ships with rerun-sdk (the venv's `rerun`, else PATH, else `python -m rerun`)."""
    local = Path(sys.executable).parent / "rerun"
    if local.is_file() and os.access(local, os.X_OK):
        return [str(local)]
    found = shutil.which("rerun")
    if found:
        return [found]
    return [sys.executable, "-m", "rerun"]


def check_recording(path: Path) -> int:
    """Raise ConfigError unless ``path`` is a readable .rrd; returns the number of recordings in it."""
    if not path.exists():
        raise ConfigError(f"{path}: no such file (write one with `deltaftc run`, which saves DIR/recording.rrd)")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    if head[:3] != b"RRF":
        raise ConfigError(f"{path}: not a rerun recording (.rrd)")
    try:
        from rerun.chunk import RrdReader

        recs = RrdReader(path).recordings()
    except Exception as exc:
        raise ConfigError(f"{path}: not a valid rerun recording: {exc}") from None
    if not recs:
        raise ConfigError(f"{path}: the file holds no recording")
    return len(recs)


def open_recording(path: Path, spawn: bool = True) -> int:
    """Open ``path`` in the rerun viewer when there is a display (and `spawn`); else print how to
    open it (the viewer's command, or in a browser).  ConfigError unless it is a readable .rrd.
    Returns the viewer's exit status (0 when only printed)."""
    check_recording(path)
    cmd = rerun_command()
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if display and spawn:
        print(f"opening {path} in the rerun viewer ({' '.join(cmd)})")
        try:
            return subprocess.call([*cmd, str(path)])
        except OSError as exc:
            raise ConfigError(f"cannot start the rerun viewer {cmd[0]}: {exc.strerror}") from None
    exe = " ".join(cmd)
    print(f"{path}: a rerun recording." + ("" if display else " No display here (DISPLAY/WAYLAND_DISPLAY unset)."))
    print("Open it with the viewer that ships with rerun-sdk:")
    print(f"    {exe} {path}")
    print("or in a browser (then open the printed http:// URL, forwarding the ports over ssh if remote):")
    print(f"    {exe} --serve-web {path}")
    return 0
