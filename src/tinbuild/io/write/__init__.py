"""Writers: the TIN, DEM, contours, meshes, mosaics and styles, each file committed atomically."""
