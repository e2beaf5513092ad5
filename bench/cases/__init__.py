"""Bench cases: every module here with NAME and run(ctx) is one case (bench/README.md)."""
