"""The paper's comparison study and the random scenarios it runs on.

Public names: ``Study``, ``Run``, ``execute_run(s)``, ``summarise``, ``efficiency_table``,
``write_outputs`` (:mod:`.compare`); the figures of Fig. 8, 9, 11, 12 (:mod:`.figures`);
``ScenarioGenerator``, ``generate_scenario``, ``write_scenario``, ``PRESETS``
(:mod:`.generate`).

Uses: core, world, objective, planning.
"""
