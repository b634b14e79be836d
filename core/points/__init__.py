"""Where shading points come from: the texels of a UV map and a camera's primary rays."""
