"""Paths the tests read: the repository root, the example missions, the recorded test data, the fake SITL."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"
DATA = ROOT / "tests" / "data"
FAKE_ARDUCOPTER = Path(__file__).with_name("fake_arducopter.py")
