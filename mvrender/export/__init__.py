"""The performance for other tools: glTF 2.0, BVH and USD files of the song's scene and animation."""
