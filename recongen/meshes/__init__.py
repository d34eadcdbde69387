"""Mesh sources, repair into the canonical frame, the ray-casting scene and the catalog."""
