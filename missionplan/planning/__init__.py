"""Planning: one Planner interface, the methods behind it, and the stages they are built from.

Sub-layers, bottom to top (each uses only those before it):

- this package: the registry (:mod:`.registry`: ``register``, ``PLANNERS``, ``PlannerOutput``),
  the contract check of a plan (:mod:`.validate`: ``check_plan``) and the plan figure
  (:mod:`.figure`: ``plot_plan``);
- :mod:`.engine`: the concurrent receding-horizon fleet (``Fleet``, ``rhc_choice``) and its
  numba kernels;
- :mod:`.stages`: GMM decomposition (Eq. 18-24) and prioritisation / allocation (Eq. 25-32);
- :mod:`.improve`: the whole-path label DP and the window DP;
- :mod:`.methods`: ``gmm-rhc``, ``best`` and the paper's baselines, one module each;
- :mod:`.make`: ``make_plan`` (run a method by name, check and score its plan),
  ``available_methods``, ``DEFAULT_METHOD``.

A new planner is a function registered with ``@register("name")`` in a module of
:mod:`.methods` (see :mod:`.registry`).

Uses: core, world, objective.
"""
