"""The objective: what a plan is worth, apart from any algorithm that plans.

Owns the payoff model (:mod:`.payoff_model`: look counts, increments dP and the payoff P_M^T of
Eq. 4-8, the ideal paths of Sect. 2.1 / Eq. 9-10), the certified upper bound on any valid plan's
payoff (:mod:`.bounds`) and the payoff of cells actually flown (:mod:`.flown`, for the flight
report).

Public names: ``payoff_of_paths``, ``look_counts``, ``ideal_payoff``, ``ideal_looks``
(:mod:`.payoff_model`); ``certified_bound`` (:mod:`.bounds`); ``payoff_of_cells``
(:mod:`.flown`).

Uses: core, world.
"""
