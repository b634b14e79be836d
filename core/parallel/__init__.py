"""The bake loop: points in chunks of whole rows, each chunk a self-contained task, run in this process or in worker processes."""
