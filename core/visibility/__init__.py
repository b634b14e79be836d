"""Visibility, called with whole arrays of segments: the narrow interface, its Embree and mathutils-BVH backends, and the occluder bounds that settle fully lit points without rays."""
