"""Hessian LLE: neighbourhoods, the estimator's null space, sampling, extension, normalization."""
