"""Load (issue 8 part 6): 20 simulated vehicles, 500 items each, 20 % loss each way: every upload succeeds and verifies."""

from __future__ import annotations

import time

import pytest

from missionplan.export.mission import VehicleMission
from sitl.gcs.verify import compare_items
from sitl.gcs.fleet_upload import FleetUploader
from sitl.vehicle import SimFleet, VehicleConfig

from helpers.sim_missions import fence_items, mission


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_twenty_vehicles_500_items_20_percent_loss_all_verify():
    n = 20
    cfg = VehicleConfig(atomic_upload=False)
    with SimFleet(n, base_port=0, seed=3, config=cfg, faults=dict(loss_rx=0.2, loss_tx=0.2)) as fleet:
        time.sleep(0.15)
        conns = {v.sysid: f"udpout:127.0.0.1:{v.port}" for v in fleet.vehicles}
        missions = [VehicleMission(v.sysid, mission(500, seed=v.sysid), fence=fence_items()) for v in fleet.vehicles]
        t0 = time.monotonic()
        results = FleetUploader(conns, verify=True, retries=2).upload(missions)
        elapsed = time.monotonic() - t0
        bad = [r.summary() for r in results if not r.ok]
        assert not bad, bad
        assert all(r.reports[0].verified in ("download", "settled") for r in results)
        for vm, veh in zip(missions, fleet.vehicles):
            assert compare_items(vm.mission, veh.mission) == [], f"vehicle {veh.sysid}"
            assert len(veh.fence) == 4
    print(f"20 x 500 items at 20 % loss: {elapsed:.1f} s")
    assert elapsed < 90
