"""The planning engine: the concurrent receding-horizon fleet and the kernels behind it.

Public names: ``Fleet``, ``rhc_choice``, ``guide_choice``, ``value_guide``, ``target_max``,
``GAIN_EPS`` (:mod:`.fleet`); the numba kernels (:mod:`.kernels`).
"""
