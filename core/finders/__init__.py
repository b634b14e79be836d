"""The paper's discontinuity finders on one segment or row (Section 2 and 3.3).

Random Seed Bisection, Voronoi Search, the two-discontinuity finder with row coherence, Minimum Finding.
"""
