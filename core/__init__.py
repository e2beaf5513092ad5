"""Voxel Optics core: volumes, readers, transfer functions, optics and the reference renderer (no bpy)."""
