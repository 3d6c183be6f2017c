"""Refinement of a flat map: untangling, stretch minimization, the Tutte path."""
