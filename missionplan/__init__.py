"""missionplan: multi-UAV search planning (GMM-RHC), MAVLink missions, upload and flight monitoring.

Layers, bottom to top (docs/architecture.md): :mod:`.core`, :mod:`.world`, :mod:`.objective`,
:mod:`.planning`, :mod:`.study`, :mod:`.export`, then (with :mod:`sitl`) :mod:`.flight` and
:mod:`.cli`.
"""

__version__ = "0.1.0"
