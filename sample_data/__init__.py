"""Synthetic sample volumes (generated, no downloads) and a fetcher for the real ones."""
