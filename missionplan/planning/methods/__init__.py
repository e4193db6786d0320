"""The planning methods, one module each, all behind one interface (:mod:`missionplan.planning.registry`).

- :mod:`.gmm_rhc`: ``gmm-rhc``, the paper's planner (Yao, Wang & Ji 2017);
- :mod:`.best`: ``best``, missionplan's improved planner (restarts and path DPs on top of GMM-RHC);
- :mod:`.baselines`: the paper's comparison methods ``rhc``, ``voronoi-rhc``, ``hill-climbing``,
  ``zamboni``, ``random`` and ``ideal``.

Importing this package registers all of them.
"""

from missionplan.planning.methods import baselines, best, gmm_rhc

__all__ = ("baselines", "best", "gmm_rhc")
