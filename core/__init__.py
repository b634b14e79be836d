"""The algorithm, numpy only and never bpy: Ouellette & Fiume's visible-domain
approximation for polygonal area lights, vectorised over shading points."""
