"""Integration over a visible domain.

Lambert's polygon formula with horizon clipping, and the low-degree triangle cubature of Section 4.
"""
