"""Distortion metrics and facts about UV meshes."""
