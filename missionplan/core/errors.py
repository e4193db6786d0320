"""Errors that reach the user as one clear line (the CLI maps them to exit code 2)."""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input: names the file and the field that is wrong.

    ``str(err)`` reads ``FILE: FIELD: MESSAGE`` (field omitted when the whole
    file is at fault), e.g. ``s.toml: vehicles[2].start_m: inside no-fly zone``.
    """

    def __init__(self, path: str | Path | None, field: str | None, message: str):
        self.path = None if path is None else str(path)
        self.field = field
        self.message = message
        parts = [p for p in (self.path, field, message) if p]
        super().__init__(": ".join(parts))


class ScenarioError(InputError):
    """A scenario TOML that breaks the contract (spec: Scenario)."""


class PlanError(InputError):
    """A plan JSON that breaks the contract (spec: Plan)."""


class CommandError(Exception):
    """A failure a command reports as one line, with its exit code (default 1)."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code
