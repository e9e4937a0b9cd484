"""Readers: every input kind (text, vector, lidar, raster, lines) into points and lines."""
