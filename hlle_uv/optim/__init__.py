"""Numerical optimizers the refinement runs: preconditioned, bound-aware L-BFGS."""
