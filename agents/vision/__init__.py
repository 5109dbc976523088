"""Vision as pure functions on arrays: crop rows, row model, Hough, LOESS, follower, NDVI."""
