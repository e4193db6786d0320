"""Core types and I/O: the contract formats and the errors every layer raises.

Owns the scenario (TOML, the contract's "Scenario") and the plan (JSON, "Plan") as frozen
dataclasses with their validating readers and writers, the errors that reach the user as one
line (exit code 2), and atomic file writes (temp file, then rename).

Public names:

- :mod:`.scenario`: ``Scenario``, ``Area``, ``Origin``, ``Sensor``, ``Flight``, ``Building``,
  ``VehicleSpec``, ``PlannerConfig``, ``load_scenario``, ``parse_scenario``;
- :mod:`.plan`: ``Plan``, ``VehiclePath``, ``MOVES``, ``HEADINGS_DEG``, ``heading_index``,
  ``headings_from_cells``;
- :mod:`.errors`: ``InputError``, ``ScenarioError``, ``PlanError``, ``CommandError``;
- :mod:`.fileio`: ``atomic_write_text``, ``atomic_write_bytes``, ``atomic_write_json``,
  ``atomic_savefig``, ``read_json``.

Imports nothing of the project.
"""
