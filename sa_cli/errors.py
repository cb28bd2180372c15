"""Typed errors. The CLI turns every `SaError` into one line naming the file and the problem (exit 2)."""

from __future__ import annotations

from pathlib import Path


class SaError(Exception):
    """Base class of every error `sa` raises on purpose.

    Args:
        message: what is wrong, in one line.
        path: the file (or directory) the problem is about, if any.
    """

    exit_code = 2

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.path = None if path is None else str(path)

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


class LogFormatError(SaError):
    """A recording cannot be read: not a recognised container, corrupt, truncated beyond use."""


class TransformError(LogFormatError):
    """A frame is unknown, two frames are not connected, or a stamp lies outside the recorded span (`/tf`)."""


class SchemaError(SaError):
    """A recording is readable but does not hold what the schema / topic map requires."""


class ConfigError(SaError):
    """A configuration value, TOML file or command-line option is invalid."""


class OutputExistsError(SaError):
    """An output exists and `--force` was not given."""


class CloudError(SaError):
    """A point cloud cannot be read or is unusable."""


class StatsError(SaError):
    """A table cannot be analysed as requested (missing columns, too few subjects, ...)."""


class SimulationError(SaError):
    """A simulation (study generator, PyBullet) cannot run with the given inputs."""


class CheckFailed(SaError):
    """A requested check on a result was run and failed (exit code 1, not 2): an accuracy below
    ``--min-accuracy``, problems found by ``sa study check``.

    Inputs that could not be read are not a failed check: that is `PartialFailure`.
    """

    exit_code = 1


class PartialFailure(SaError):
    """``--strict`` was given and some inputs of a batch command failed (exit code 2: they are bad inputs).

    The contract every batch command keeps (docs/outputs.md, "--strict"):

    - each failed input was already reported, one ``warning:`` line naming it (or in the ``failures`` of
      ``--json``), and every other input was processed and its outputs written;
    - the error is then one line, ``[PATH: ]N of M <inputs> failed (--strict)``, PATH being what was
      written (a run directory or file) when there is one; build it with `PartialFailure.of`;
    - exit code 2, as for any bad input. Without ``--strict`` the command exits 0 as long as one input
      succeeded.

    The former ``ReplayFailed`` (``sa infer``) and ``FitBetaFailed`` (``sa fit-beta``) are subclasses.
    """

    exit_code = 2

    @classmethod
    def of(cls, failed: int, total: int | None = None, what: str = "input(s)",
           path: str | Path | None = None) -> PartialFailure:
        """The error of `failed` of `total` inputs (called `what`, e.g. "recording(s)") failing."""
        counted = f"{failed} of {total}" if total is not None else str(failed)
        return cls(f"{counted} {what} failed (--strict)", path)


class IncompleteRunError(SaError):
    """A run or study directory has no ``manifest.json``: it was interrupted or is still being written."""


class ResourceLimitError(SaError):
    """An input asks for more memory or work than the configured cap allows (a decompression bomb, a huge count)."""
