"""Reading and validating the project's TOML files (parameters, scenarios, campaign specs).

Every failure is a `ConfigError` naming the file, the dotted key and what was expected, which
the CLI prints as one line with exit code 2.  `read_toml` parses a file; `Table` reads one TOML
table with typed getters and rejects the keys nobody asked for; `params_from_table` builds a
parameter dataclass (a controller's, an observer's, ...) from a table.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import fields
from pathlib import Path
from typing import Any

from deltaftc.errors import ConfigError

REQUIRED: Any = object()
"""Default of a `Table` getter whose key must be present (a missing key is an error)."""


MAX_FILE_BYTES = 2**20  # no project file comes near a MiB


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The parsed contents of ``path``; ``what`` names the kind of file in errors ("scenario file")."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_FILE_BYTES // 2**20} MiB: not a {what}")
        text = raw.decode()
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
    except RecursionError:
        raise ConfigError(f"{path}: TOML nested too deeply (not a {what})") from None


def is_number(x: Any) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))


class Table:
    """One TOML table, read through typed getters that name the file and the dotted key in errors.

    ``source`` is the file name, ``path`` the table's dotted path ("" for the top level, e.g.
    ``"faults.actuator[0]"``); ``data`` is the table (None: an absent table, read as empty).
    Every getter records its key; `finish` then rejects the keys that no getter asked for.
    A getter's ``default`` is returned as is when the key is absent; `REQUIRED` makes the key
    mandatory.
    """

    def __init__(self, source: str, path: str, data: Any):
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [{path}] must be a table, got {data!r}")
        self.source, self.path, self.data = source, path, data
        self.used: set[str] = set()

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def where(self, key: str) -> str:
        """``"<file>: key '<path>.<key>'"``, the start of every error about ``key``."""
        return f"{self.source}: key '{self.path}.{key}'" if self.path else f"{self.source}: key '{key}'"

    def get(self, key: str, default: Any = None, expect: str = "a value") -> Any:
        """The value of ``key`` unchecked (``default`` when absent)."""
        self.used.add(key)
        if key not in self.data:
            if default is REQUIRED:
                raise ConfigError(f"{self.where(key)} is missing (expected {expect})")
            return default
        return self.data[key]

    def entries(self) -> dict[str, Any]:
        """All the key/value pairs, each counted as read (for tables whose keys are names)."""
        self.used |= set(self.data)
        return self.data

    def num(
        self,
        key: str,
        default: Any = None,
        lo: float = -math.inf,
        hi: float = math.inf,
        unit: str = "",
        *,
        above: float | None = None,
        below: float | None = None,
    ) -> float:
        """A finite number in [lo, hi] (ints become floats); ``above`` / ``below``: strict bounds
        instead (a number > above, < below)."""
        if above is None and below is None:
            one_sided = {
                (False, True): f"a number >= {lo:g}",
                (True, False): f"a number <= {hi:g}",
                (True, True): "a number",
            }
            expect = one_sided.get((math.isinf(lo), math.isinf(hi)), f"a number in [{lo}, {hi}]")
        else:
            expect = " and ".join(
                [f"a number > {above}"] * (above is not None)
                + [("" if above is not None else "a number ") + f"< {below}"] * (below is not None)
            )
        expect += f" {unit}" if unit else ""
        v = self.get(key, default, expect)
        if v is default and default is not REQUIRED:
            return v
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and lo <= float(v) <= hi
        if not ok or (above is not None and not v > above) or (below is not None and not v < below):
            raise ConfigError(f"{self.where(key)} must be {expect}, got {v!r}")
        return float(v)

    def integer(self, key: str, default: Any = None, lo: int = 0, hi: int | None = None, expect: str = "") -> int:
        """An integer in [lo, hi] (hi None: no upper bound); ``expect`` replaces the range in errors."""
        expect = expect or (f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]")
        v = self.get(key, default, expect)
        if v is default and default is not REQUIRED:
            return v
        if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
            raise ConfigError(f"{self.where(key)} must be {expect}, got {v!r}")
        return v

    def string(self, key: str, default: Any = None) -> str:
        """A string."""
        v = self.get(key, default, "a string")
        if v is default and default is not REQUIRED:
            return v
        if not isinstance(v, str):
            raise ConfigError(f"{self.where(key)} must be a string, got {v!r}")
        return v

    def choice(self, key: str, choices: tuple[str, ...], default: Any = None) -> str:
        """One of the strings ``choices``."""
        expect = f"one of {list(choices)}"
        v = self.get(key, default, expect)
        if v is default and default is not REQUIRED:
            return v
        if not isinstance(v, str) or v not in choices:
            raise ConfigError(f"{self.where(key)} must be {expect}, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = None) -> bool:
        """true or false."""
        v = self.get(key, default, "true or false")
        if v is default and default is not REQUIRED:
            return v
        if not isinstance(v, bool):
            raise ConfigError(f"{self.where(key)} must be true or false, got {v!r}")
        return v

    def numbers(self, key: str, n: int, default: Any = None) -> list[float]:
        """A list of ``n`` numbers (as floats)."""
        v = self.get(key, default, f"a list of {n} numbers")
        if v is default and default is not REQUIRED:
            return v
        if not (isinstance(v, list) and len(v) == n and all(_real(x) for x in v)):
            raise ConfigError(f"{self.where(key)} must be a list of {n} numbers, got {v!r}")
        return [float(x) for x in v]

    def strings(self, key: str, default: Any = None, what: str = "strings") -> list[str]:
        """A non-empty list of strings; ``what`` names them in errors ("controller names")."""
        v = self.get(key, default, f"a non-empty list of {what}")
        if v is default and default is not REQUIRED:
            return v
        if not (isinstance(v, list) and v and all(isinstance(x, str) for x in v)):
            raise ConfigError(f"{self.where(key)} must be a non-empty list of {what}, got {v!r}")
        return v

    def sub(self, key: str, required: bool = False) -> Table:
        """The sub-table ``key`` (empty when absent and not ``required``)."""
        v = self.get(key, REQUIRED if required else None, "a table")
        return Table(self.source, f"{self.path}.{key}" if self.path else key, v)

    def finish(self) -> None:
        """Reject every key that no getter asked for."""
        for k in self.data:
            if k not in self.used:
                raise ConfigError(f"{self.where(k)} is unknown (expected one of {sorted(self.used)})")


def _real(x: Any) -> bool:
    return is_number(x)


def params_from_table(cls: type, table: dict[str, Any], where: str) -> Any:
    """An instance of the parameter dataclass ``cls`` from a TOML table, rejecting unknown keys
    and values whose type differs from the field's default (ints are accepted for floats);
    ``where`` starts the error messages (``"<file>: [controller.hinf]"``)."""
    names = {f.name: f for f in fields(cls)}
    kw: dict[str, Any] = {}
    for k, v in table.items():
        if k not in names:
            raise ConfigError(f"{where}: unknown key '{k}' (expected one of {sorted(names)})")
        default = getattr(cls(), k)
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise ConfigError(f"{where}: key '{k}' must be true or false, got {v!r}")
        elif isinstance(default, (int, float)):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}: key '{k}' must be a number, got {v!r}")
            v = float(v)
            if not math.isfinite(v):
                raise ConfigError(f"{where}: key '{k}' must be a finite number, got {v!r}")
        elif isinstance(default, str) and not isinstance(v, str):
            raise ConfigError(f"{where}: key '{k}' must be a string, got {v!r}")
        kw[k] = v
    try:
        return cls(**kw)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None
