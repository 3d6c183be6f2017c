"""Refinement of a flat map: untangling, stretch minimization, the Tutte path.

- :mod:`~hlle_uv.refine.stage`: :func:`refine` and :func:`prepare`, what the pipeline calls;
- :mod:`~hlle_uv.refine.reference`: the 3D reference shapes and the energies;
- :mod:`~hlle_uv.refine.preconditioner`: the sparse solves L-BFGS starts from;
- :mod:`~hlle_uv.refine.untangle`: untangling, and the repairs of a map that overlaps itself;
- :mod:`~hlle_uv.refine.polish`: the conformal polish of a nearly isometric map;
- :mod:`~hlle_uv.refine.tutte`: Tutte's embeddings, injective by construction;
- :mod:`~hlle_uv.refine.bijective`: Newton in a scaffold, from an injective start;
- :mod:`~hlle_uv.refine.budget`: the vertex updates a refinement's minimizations share.

The minimizer itself is :func:`hlle_uv.optim.lbfgs.minimize`.
"""
