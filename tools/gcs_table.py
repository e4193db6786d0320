#!/usr/bin/env python3
"""Print, write or check the README's table of what each ground station loads from each file (issue 18).

Runs the loader check (tests/helpers/gcs_loaders.py: QGroundControl 4.4 / 5.0 / master,
Mission Planner and MAVProxy, as their code loads files) over every mission set in
missions/ and compares what each ground station would upload with the set's items.
Needs the ``test`` extra (MAVProxy). Usage::

    python tools/gcs_table.py            # print the table
    python tools/gcs_table.py --write    # replace the block between <!-- gcs-loaders --> markers in README.md
    python tools/gcs_table.py --check    # exit 1 if the README's block is not what the files give
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from helpers.gcs_table import loader_table  # noqa: E402

README = ROOT / "README.md"
BEGIN, END = "<!-- gcs-loaders -->", "<!-- /gcs-loaders -->"


def mission_sets() -> list[Path]:
    """The mission set directories in missions/."""
    return sorted(p.parent for p in (ROOT / "missions").glob("*/missions.json"))


def block() -> str:
    sets = mission_sets()
    names = ", ".join(p.name for p in sets)
    return (f"{BEGIN}\nWhat each ground station loads, the same as the mission set holds it "
            f"(`python tools/gcs_table.py` over the {len(sets)} sets in `missions/`: {names}; "
            f"\"-\": it has no way to open that file as that kind):"
            f"\n\n{loader_table(sets, 'per vehicle')}\n{END}")


def readme_block(text: str) -> str | None:
    if BEGIN not in text or END not in text:
        return None
    return text[text.index(BEGIN):text.index(END) + len(END)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="write the block into README.md")
    ap.add_argument("--check", action="store_true", help="exit 1 if README.md's block differs")
    args = ap.parse_args(argv)
    new = block()
    text = README.read_text(encoding="utf-8")
    old = readme_block(text)
    if args.write:
        if old is None:
            print(f"README.md: no {BEGIN} ... {END} block", file=sys.stderr)
            return 2
        README.write_text(text.replace(old, new), encoding="utf-8")
    elif args.check:
        if old != new:
            print("README.md: the gcs-loaders block is not current; run python tools/gcs_table.py --write",
                  file=sys.stderr)
            return 1
    else:
        print(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
