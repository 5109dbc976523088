"""Vision benchmarks: speed (`uav bench vision`) and accuracy on the public datasets (CRBD)."""
