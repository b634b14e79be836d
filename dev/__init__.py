"""Development only, left out of the extension zip.

The demo scene, procedural scenes, exact references and exact visibility for tests and benchmarks.
"""
