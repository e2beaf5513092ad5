"""Builders of shader node groups and materials from core/ descriptions (no file formats here)."""
