"""Improvers: dynamic programs that replace whole paths or path windows by better ones.

Public names: ``LabelDescent``, ``label_construct``, ``label_path`` (:mod:`.label_dp`, whole-path
DP that remembers the cells a partial path has looked at); ``SegmentImprover``
(:mod:`.window_dp`, the exact lattice DP over a window between two fixed states); what both
share (unreachable score, heading table, sweep box, the others' blocked states, the read-back of
the best segment) is :mod:`.lattice_dp`.
"""
