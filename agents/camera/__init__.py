"""Frame sources (cameras, files, folders, the fabric's camera topics), their health, pairing."""
