"""The world model: the grid a scenario becomes, how vehicles move on it, where it is on Earth.

Owns :class:`~.grid.Grid` (the normalised prior p, detection g, the no-fly set X^R and the
occluding set X^D, look footprints with line of sight, Eq. 1-3), the lattice motion model and its
exact reachability tables (:mod:`.reach`), the separation rule between vehicles
(:mod:`.separation`, Eq. 14) and the local metric frame at the scenario's origin
(:mod:`.geodesy`).

Public names: ``Grid``, ``Vehicle``, ``footprint_offsets``, ``move_mask`` (:mod:`.grid`);
``ReachTable``, ``Viability``, ``INF``, ``heading_sequences``, ``next_headings``, ``successors``
(:mod:`.reach`); ``MIN_SEPARATION_CELLS``, ``CLOSE``, ``closest_approach`` (:mod:`.separation`);
``LocalFrame``, ``GEOD``, ``geodesic_distance_m`` (:mod:`.geodesy`).

Uses: core.
"""
