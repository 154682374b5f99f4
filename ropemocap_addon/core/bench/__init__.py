"""Benchmarks (bpy-free unless named otherwise). Run through `python -m ropemocap_addon bench NAME`."""
