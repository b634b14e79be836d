"""Visible domains of light sources (Sections 3 and 4).

A triangle's six configurations and the C002 split, quads and n-gons, and what the paper leaves to Section 6
(outline refinement, validation, subdivision, fallback).
"""
