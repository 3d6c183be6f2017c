"""Mesh and texture files: readers by format, the writers, atomic writes."""
