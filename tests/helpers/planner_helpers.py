"""Helpers for the planner tests: small in-memory scenarios (no files)."""

from __future__ import annotations

import numpy as np

from missionplan.core.scenario import Area, Building, Flight, Origin, PlannerConfig, Scenario, Sensor, VehicleSpec


def make_scenario(target, cell=10.0, gs=0.9, fov=5.0, steps=20, altitude=50.0, buildings=(),
                  vehicles=((1, (5.0, 5.0), None, None),), planner=None, name="t", seed=0) -> Scenario:
    """A Scenario built directly from values; vehicles are (id, start_m, end_m, heading)."""
    target = np.asarray(target, dtype=float)
    target = target / target.sum()
    target.setflags(write=False)
    return Scenario(
        name=name, seed=seed,
        area=Area(Origin(-35.0, 149.0, 500.0), float(cell), tuple(int(v) for v in target.shape)),
        target=target,
        sensor=Sensor(gs, fov),
        flight=Flight(altitude, int(steps), 10.0),
        buildings=tuple(buildings),
        vehicles=tuple(VehicleSpec(i, tuple(s), None if e is None else tuple(e), h) for i, s, e, h in vehicles),
        planner=planner or PlannerConfig(),
    )


def box(ix, iy, cell=10.0, height=100.0, w=1, h=1) -> Building:
    """A cuboid building covering cells [ix, ix + w) x [iy, iy + h)."""
    return Building("cuboid", ((ix + w / 2) * cell, (iy + h / 2) * cell), height, size_m=(w * cell - 1.0, h * cell - 1.0))
