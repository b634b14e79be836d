"""Visibility, called with whole arrays of segments.

The narrow interface, its Embree and mathutils-BVH backends, and the occluder bounds that settle fully lit points
without rays.
"""
