"""The bake loop: points in chunks of whole rows.

Each chunk is a self-contained task, run in this process or in worker processes.
"""
