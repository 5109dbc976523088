"""The NDVI agent: vegetation index per frame, geotagged readings, the spray prescription, maps."""
