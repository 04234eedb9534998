"""Ground truth: drop datasets, placement types, HDF5 storage, dataset building."""
