"""The crop-row agent: follow crop rows with the camera, flying the thesis mission."""
