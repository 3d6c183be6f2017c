"""Mesh topology, measures and the input checks."""
