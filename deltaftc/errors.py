"""Exceptions with messages meant for users (the CLI prints them and exits 2)."""


class DeltaFTCError(Exception):
    """Base class: a user-facing error; the CLI prints the message, no traceback."""


class ConfigError(DeltaFTCError):
    """A parameter or scenario file is missing, malformed or out of range."""


class WorkspaceError(DeltaFTCError):
    """A point or slider configuration is outside the robot's workspace."""


class GLUnavailableError(DeltaFTCError):
    """No OpenGL context could be created for offscreen rendering."""


class PlanningError(DeltaFTCError):
    """No feasible path or trajectory: blocked goal, clearance, force or timing violation."""


class EnvironmentFailure(Exception):
    """The run's execution environment failed (e.g. a lost Dask scheduler), not its input nor the
    code: what finished is saved and the run can be resumed.  The CLI prints one line and exits 3,
    without a crash report."""
