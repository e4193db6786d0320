"""Planning stages of GMM-RHC: decomposition into Gaussian subregions, their priorities and allocation.

Public names: ``GMMDecomposition``, ``SampledGMM``, ``WeightedGMM``, ``Subregion``,
``ellipse_cells`` (:mod:`.decompose`, Eq. 18-24); ``Allocator``, ``prioritise``,
``transfer_matrices`` (:mod:`.allocate`, Eq. 25-32).
"""
