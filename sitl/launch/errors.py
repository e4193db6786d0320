"""What the ArduPilot SITL launcher raises and warns (issue 7, part 2)."""

from __future__ import annotations

from missionplan.core.errors import InputError


class SITLInputError(InputError):
    """The SITL binary or a parameter file is missing (bad input: CLI exit code 2)."""


class SITLError(RuntimeError):
    """SITL failed to start, exited early or did not become ready; names the instance and quotes its output."""


class SITLTimeoutError(SITLError):
    """An instance did not reach the next readiness stage in time."""


class SITLSpeedWarning(RuntimeWarning):
    """An instance's clock runs well below the requested speedup
    (:attr:`sitl.launch.ardupilot_sitl.ArduPilotSITL.warnings_`)."""

