"""``python -m missionplan``: the same as the ``missionplan`` console script."""

from missionplan.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
