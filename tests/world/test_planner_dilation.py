"""Moving target (paper Sect. 3.5): [planner] dilation widens the GMM subregions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from missionplan.planning.make import make_plan
from missionplan.core.scenario import load_scenario


def test_dilation_scales_the_subregion_ellipses(scenario_path):
    sc = load_scenario(scenario_path("paper-scenario-2"))
    wide = replace(sc, planner=replace(sc.planner, dilation=(1.5, 1.2)))
    a = make_plan(sc, method="gmm-rhc", steps=60).extra["subregions"]
    b = make_plan(wide, method="gmm-rhc", steps=60).extra["subregions"]
    assert len(a) == len(b) > 0
    by_mean = {tuple(np.round(r["mean_m"], 3)): r for r in b}  # priorities (the order) may change
    for ra in a:
        rb = by_mean[tuple(np.round(ra["mean_m"], 3))]
        assert np.allclose(np.asarray(rb["semi_axes_m"]), np.asarray(ra["semi_axes_m"]) * [1.5, 1.2], atol=0.01)
        assert rb["cells"] >= ra["cells"]  # cell counts
