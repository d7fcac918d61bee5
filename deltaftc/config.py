"""Reading the project's TOML files (parameters, scenarios, campaign specs) with one kind of error.

Every failure is a `ConfigError` naming the file and what is wrong, which the CLI prints as one
line with exit code 2.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from deltaftc.errors import ConfigError


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The parsed contents of ``path``; ``what`` names the kind of file in errors ("scenario file")."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a {what}") from None
    except PermissionError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (expected a TOML {what})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None
