"""ArduPilot SITL bridge against tests/helpers/fake_arducopter.py: readiness, tear-down, failures (issue 7.2).

The fake takes arducopter's command line and speaks MAVLink 2 over TCP as
``docs/ardupilot.md`` describes SITL; its boot delays are shortened
through environment variables. Instance numbers are picked so that every port
is free (no fixed well-known ports).
"""

from __future__ import annotations

import os
import random
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.launch import ardupilot_sitl as ap, errors, locate, readiness
from sitl.launch.ardupilot_sitl import ArduPilotSITL
from sitl.launch.errors import SITLError, SITLTimeoutError
from helpers.paths import ROOT, FAKE_ARDUCOPTER

FAKE = FAKE_ARDUCOPTER
FAST = {"FAKE_SITL_HEARTBEAT_S": "0.2", "FAKE_SITL_STORAGE_S": "0.6", "FAKE_SITL_EKF_S": "1.2"}
STORAGE_S, EKF_S = float(FAST["FAKE_SITL_STORAGE_S"]), float(FAST["FAKE_SITL_EKF_S"])
HOMES = [(1, -35.363261, 149.165230, 584.0, 90.0), (2, -35.363300, 149.166000, 584.0, 0.0)]

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def parm(tmp_path):
    p = tmp_path / "copter.parm"
    p.write_text("FRAME_CLASS 1\nWPNAV_SPEED 500\n")
    return p


def first_free(n: int) -> int:
    """A random free block of instance numbers (keeps parallel runs apart)."""
    return locate.find_free_instances(n, start=random.randint(100, 4000))


def sitl(parm, tmp_path, homes=HOMES, env=None, **kw) -> ArduPilotSITL:
    kw.setdefault("workdir", tmp_path / "sitl")
    kw.setdefault("measure_clock_s", 0.0)  # no reading on after ready to measure the clock (test time)
    return ArduPilotSITL(FAKE, parm, homes, first_instance=first_free(len(homes)), env={**FAST, **(env or {})}, **kw)


def running(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def procs_in(root: Path) -> list[int]:
    """Live processes whose working directory lies under ``root`` (an orphan would show up here)."""
    root = str(root.resolve())
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cwd = os.readlink(f"/proc/{d}/cwd")
            except OSError:
                continue
            if (cwd == root or cwd.startswith(root + os.sep)) and running(int(d)):
                out.append(int(d))
    return out


def wait_gone(pids, timeout=8.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in pids if running(p)]
        if not alive:
            return []
        time.sleep(0.05)
    return [p for p in pids if running(p)]


class Client:
    """A bare pymavlink TCP client (stands in for the uploader / monitor)."""

    def __init__(self, url: str):
        host, port = url.split(":")[1:]
        self.sock = socket.create_connection((host, int(port)), timeout=5)
        self.mav = mavlink2.MAVLink(None, srcSystem=250, srcComponent=190)
        self.mav.robust_parsing = True

    def send(self, msg):
        self.sock.sendall(msg.pack(self.mav))

    def recv(self, kind: str, timeout: float = 5.0, pred=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                break
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == kind and pred(m):
                    return m
        raise AssertionError(f"no {kind} within {timeout} s")

    def close(self):
        self.sock.close()


def test_two_instances_become_ready_and_are_torn_down(parm, tmp_path):
    # storage late enough that the first probe surely comes before it, even on a loaded machine
    s = sitl(parm, tmp_path, speed_m_s=12.0, env={"FAKE_SITL_STORAGE_S": "1.5", "FAKE_SITL_EKF_S": "2.0"})
    with s:
        n0 = s.instances_[1]
        assert s.instances_ == {1: n0, 2: n0 + 1}
        ready = s.wait_ready(timeout=30)
        pids = list(s.pids_.values())
        for sysid, r in ready.items():
            # mission storage was probed while it was not ready, and the EKF wait outlasted the pre-arm bit
            assert r.storage_refusals >= 1 and r.storage_s >= 1.5
            assert r.ekf_s >= 2.0 and r.ready_text_seen
            assert any("Need Position Estimate" in t for t in r.prearm_texts)
            assert (r.workdir / "eeprom.bin").is_file() and r.workdir.parent == (tmp_path / "sitl").resolve()
        assert ready[1].workdir != ready[2].workdir
        conns = s.connections
        assert conns == {1: f"tcp:127.0.0.1:{5760 + 10 * n0}", 2: f"tcp:127.0.0.1:{5770 + 10 * n0}"}
        # the probe let go of the port: an outside client gets the vehicle, and the mission's parameters took effect
        c = Client(conns[2])
        hb = c.recv("HEARTBEAT")
        assert hb.get_srcSystem() == 2 and hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        # telemetry the probe asked for keeps flowing to the next client (ArduPilot keeps rates per channel)
        gpi = c.recv("GLOBAL_POSITION_INT")
        assert abs(gpi.lat / 1e7 - HOMES[1][1]) < 1e-6 and abs(gpi.lon / 1e7 - HOMES[1][2]) < 1e-6
        c.recv("MISSION_CURRENT")
        c.send(mavlink2.MAVLink_param_request_read_message(2, 1, b"WPNAV_SPEED", -1))
        assert c.recv("PARAM_VALUE").param_value == 1200.0  # missionplan.parm loads after the base file
        c.close()
        assert sorted(procs_in(tmp_path / "sitl")) == sorted(pids)
    assert wait_gone(pids, timeout=1.0) == []
    assert procs_in(tmp_path / "sitl") == []
    assert (tmp_path / "sitl" / "sysid1" / "sitl.log").is_file()  # a given workdir is kept


@pytest.mark.timeout(90)
def test_mavsdk_uploads_and_downloads_after_ready(parm, tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    with sitl(parm, tmp_path, homes=HOMES[:1]) as s:
        s.wait_ready(timeout=30)
        url = s.connections[1].replace("tcp:", "tcpout://")
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(m.add_any_connection(url)) == 0
            system = m.first_autopilot(10.0)
            assert system is not None
            lat0, lon0 = round(HOMES[0][1] * 1e7), round(HOMES[0][2] * 1e7)
            items = [MissionItem(seq=i, frame=0 if i == 0 else 6, command=22 if i == 1 else 16, current=int(i == 0),
                                 autocontinue=1, x=lat0 + 1000 * i, y=lon0, z=30.0, mission_type=0) for i in range(6)]
            MissionRaw(system).upload_mission(items)  # raises unless SUCCESS
            back = MissionRaw(system).download_mission()
        finally:
            m.destroy()
    assert [(b.seq, b.command, b.frame, b.x) for b in back[1:]] == [(i, items[i].command, 3, items[i].x)
                                                                     for i in range(1, 6)]
    assert back[0].x == lat0 and back[0].command == 16  # seq 0 comes back as the vehicle's home


def test_storage_only_readiness_then_ekf(parm, tmp_path):
    with sitl(parm, tmp_path, homes=HOMES[:1], env={"FAKE_SITL_EKF_S": "2.0"}) as s:
        r = s.wait_ready(timeout=30, require_ekf=False)[1]
        assert r.ekf_s is None and r.storage_s < 2.0  # did not wait for the EKF
        r2 = s.wait_ready(timeout=30)[1]  # reconnects and waits for the EKF too
        assert r2.ekf_s is not None and r2.ekf_s >= 2.0


def test_clock_slower_than_speedup_is_measured_and_warned(parm, tmp_path):
    # ArduPilot SITL on a loaded machine: the clock runs below --speedup (each instance at its own rate)
    with sitl(parm, tmp_path, speedup=10, env={"FAKE_SITL_CLOCK_FACTOR": "0.5", "FAKE_SITL_EKF_S": "20"}) as s:
        with pytest.warns(errors.SITLSpeedWarning, match=r"slower than --speedup 10 \(sysid 1 5\.\d+x, sysid 2"):
            ready = s.wait_ready(timeout=30)
        for r in ready.values():
            assert 4.0 < r.achieved_speedup < 6.0
        assert len(s.warnings_) == 1
    with sitl(parm, tmp_path, homes=HOMES[:1], speedup=10, env={"FAKE_SITL_EKF_S": "30"}) as s:
        r = s.wait_ready(timeout=30)[1]
        assert 9.5 < r.achieved_speedup < 10.5 and s.warnings_ == []
    # ready within 0.4 wall s: wait_ready reads on (at most measure_clock_s) until the clock has been seen long enough
    with sitl(parm, tmp_path, homes=HOMES[:1], speedup=50, measure_clock_s=2.5,
              env={"FAKE_SITL_EKF_S": "20", "FAKE_SITL_CLOCK_FACTOR": "0.5"}) as s:
        t0 = time.monotonic()
        with pytest.warns(errors.SITLSpeedWarning, match=r"sysid 1 2\d\.\dx"):
            r = s.wait_ready(timeout=30)[1]
        assert 20.0 < r.achieved_speedup < 30.0 and time.monotonic() - t0 < 10.0


def test_ekf_fallback_without_ekf_report(parm, tmp_path, monkeypatch):
    monkeypatch.setattr(readiness, "EKF_REPORT_GRACE_S", 0.5)
    with sitl(parm, tmp_path, homes=HOMES[:1], env={"FAKE_SITL_NO_EKF_REPORT": "1"}) as s:
        r = s.wait_ready(timeout=30)[1]
        assert r.ekf_s >= EKF_S  # position 0,0 until the fix (notes), so the fallback still waits


def test_udp_link_plane(parm, tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.bind(("127.0.0.1", 0))
        port = u.getsockname()[1]
        u.settimeout(5)
        with sitl(parm, tmp_path, homes=HOMES[1:], link="udp", udp_ports=[port], vehicle="plane",
                  speed_m_s=18.0) as s:
            s.wait_ready(timeout=30, require_ekf=False)
            assert s.connections == {2: f"udpin:127.0.0.1:{port}"}
            assert "AIRSPEED_CRUISE 18" in (s.workdirs_[2] / "missionplan.parm").read_text()
            mav = mavlink2.MAVLink(None)
            mav.robust_parsing = True
            deadline, hb = time.monotonic() + 5, None
            while hb is None and time.monotonic() < deadline:
                msgs = mav.parse_buffer(u.recv(4096)) or []
                hb = next((m for m in msgs if m.get_type() == "HEARTBEAT"), None)
            assert hb is not None and hb.get_srcSystem() == 2
            assert hb.type == mavlink2.MAV_TYPE_FIXED_WING  # --model plane


def test_keyboard_interrupt_tears_down(parm, tmp_path):
    s = sitl(parm, tmp_path, homes=HOMES[:1])
    with pytest.raises(KeyboardInterrupt):
        with s:
            pids = list(s.pids_.values())
            raise KeyboardInterrupt
    assert wait_gone(pids, timeout=1.0) == [] and procs_in(tmp_path / "sitl") == []


def test_sigterm_ignored_escalates_to_sigkill(parm, tmp_path, monkeypatch):
    monkeypatch.setattr(ap, "TERM_GRACE_S", 0.5)
    s = sitl(parm, tmp_path, homes=HOMES[:1], env={"FAKE_SITL_IGNORE_SIGTERM": "1"})
    s.start()
    pids = list(s.pids_.values())
    t = time.monotonic()
    s.stop()
    assert time.monotonic() - t < 3.0
    assert wait_gone(pids, timeout=1.0) == []
    s.stop()  # idempotent


def test_temporary_workdir_removed(parm, tmp_path):
    s = ArduPilotSITL(FAKE, parm, HOMES[:1], first_instance=first_free(1), env=FAST)
    with s:
        wd = s.workdirs_[1]
        assert wd.is_dir() and wd.name == "sysid1"
    assert not wd.exists()


def test_exits_early_names_instance_and_quotes_output(parm, tmp_path):
    s = sitl(parm, tmp_path, env={"FAKE_SITL_EXIT_AFTER_S": "0.5", "FAKE_SITL_EXIT_CODE": "3"})
    with pytest.raises(SITLError) as err:
        s.start()
        s.wait_ready(timeout=20)
    msg = str(err.value)
    assert "exited with code 3" in msg and "-I " in msg and "PANIC: simulated failure" in msg
    assert "sitl.log" in msg and "--sysid" in msg
    assert procs_in(tmp_path / "sitl") == [] and s.pids_ == {}


def test_missing_defaults_inside_sitl(parm, tmp_path):
    # a defaults file that vanishes between the check and the launch: SITL aborts, the bridge reports it
    s = sitl(parm, tmp_path, homes=HOMES[:1], extra_args=["--defaults", str(tmp_path / "gone.parm")])
    with pytest.raises(SITLError, match=r"exited with code 1(.|\n)*gone.parm"):
        s.start()


def test_ready_timeout_names_the_stage(parm, tmp_path):
    s = sitl(parm, tmp_path, homes=HOMES[:1], env={"FAKE_SITL_EKF_S": "1000"})
    with pytest.raises(SITLTimeoutError) as err:
        with s:
            s.wait_ready(timeout=30, require_ekf=False)  # storage ready: now only the EKF is missing
            t = time.monotonic()
            s.wait_ready(timeout=1.0)
    assert time.monotonic() - t < 10
    msg = str(err.value)
    assert "sysid 1" in msg and "EKF" in msg and "PreArm: Need Position Estimate" in msg
    assert procs_in(tmp_path / "sitl") == []


def test_no_heartbeat_times_out(parm, tmp_path):
    s = sitl(parm, tmp_path, homes=HOMES[:1], env={"FAKE_SITL_HEARTBEAT_S": "100"})
    with pytest.raises(SITLTimeoutError, match="not started(.|\n)*first HEARTBEAT from system 1"):
        s.start(timeout=1.0)
    assert procs_in(tmp_path / "sitl") == []


def test_port_in_use_is_refused(parm, tmp_path):
    n = first_free(1)
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", locate.instance_ports(n)[0]))
        busy.listen(1)
        s = ArduPilotSITL(FAKE, parm, HOMES[:1], first_instance=n, workdir=tmp_path / "sitl", env=FAST)
        with pytest.raises(SITLError, match="already in use"):
            s.start()
        assert locate.find_free_instances(1, start=n) > n
    assert procs_in(tmp_path / "sitl") == []


CHILD = textwrap.dedent("""
    import os, signal, sys, time
    sys.path.insert(0, {root!r})
    from sitl.launch.ardupilot_sitl import ArduPilotSITL
    s = ArduPilotSITL({fake!r}, {parm!r}, [(1, -35.0, 149.0, 584.0, 0.0), (2, -35.001, 149.0, 584.0, 0.0)],
                      first_instance={first}, workdir={wd!r}, env={env!r})
    s.start()
    print(" ".join(str(p) for p in s.pids_.values()), flush=True)
    if {mode!r} == "kill":
        os.kill(os.getpid(), signal.SIGKILL)   # no clean-up code runs: SITL must notice its parent died
    sys.exit(0)                                # atexit must stop the instances
""")


@pytest.mark.parametrize("mode", ["atexit", "kill"])
def test_no_orphans_when_the_parent_exits(parm, tmp_path, mode):
    wd = tmp_path / "sitl"
    code = CHILD.format(root=str(ROOT), fake=str(FAKE), parm=str(parm), first=first_free(2), wd=str(wd),
                        env=FAST, mode=mode)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    pids = [int(p) for p in out.stdout.split()]
    assert len(pids) == 2, out.stderr
    assert wait_gone(pids, timeout=8.0) == []
    assert procs_in(wd) == []


def test_never_listening_times_out_at_start(parm, tmp_path):
    # SERIAL0 moved off TCP: the port never opens, start() gives up naming the port and quoting the output
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.bind(("127.0.0.1", 0))
        s = sitl(parm, tmp_path, homes=HOMES[:1], extra_args=["--serial0", f"udpclient:127.0.0.1:{u.getsockname()[1]}"])
        with pytest.raises(SITLTimeoutError) as err:
            s.start(timeout=1.0)
    msg = str(err.value)
    assert "not started" in msg and f"127.0.0.1:{5760 + 10 * s._keep[0].instance}" in msg and "last output of" in msg
    assert procs_in(tmp_path / "sitl") == []


def test_ready_with_arming_checks_disabled(tmp_path):
    # ARMING_CHECK 0: ArduPilot's pre-arm bit is present but never enabled nor healthy; the EKF decides
    parm = tmp_path / "nochecks.parm"
    parm.write_text("ARMING_CHECK 0\n")
    with sitl(parm, tmp_path, homes=HOMES[:1]) as s:
        r = s.wait_ready(timeout=30)[1]
    assert r.ekf_s >= EKF_S


def test_auto_instances_survive_a_lost_port_race(parm, tmp_path, monkeypatch):
    # a port taken between the free-port check and SITL's bind: 'auto' relaunches on the next free block
    n = first_free(1)
    real_find = locate.find_free_instances
    calls = []

    def find(count, start=0):
        calls.append(start)
        return n if len(calls) == 1 else real_find(count, start=max(start, n + 1))

    monkeypatch.setattr(ap, "find_free_instances", find)
    monkeypatch.setattr(ap, "port_free", lambda port: True)  # the check sees the port free ...
    with socket.socket() as thief:
        thief.bind(("0.0.0.0", locate.instance_ports(n)[0]))  # ... but it is taken when SITL binds
        thief.listen(1)
        s = ArduPilotSITL(FAKE, parm, HOMES[:1], first_instance="auto", workdir=tmp_path / "sitl", env=FAST)
        with s:
            # relaunched past n (a further relaunch when the next block is busy too: ports in the ephemeral range)
            assert s.instances_[1] > n and len(calls) >= 2
            s.wait_ready(timeout=30, require_ekf=False)
        # a fixed instance number is not moved: the lost race is an error naming the port
        s = ArduPilotSITL(FAKE, parm, HOMES[:1], first_instance=n, workdir=tmp_path / "sitl2", env=FAST)
        with pytest.raises(SITLError, match="bind failed"):
            s.start()
