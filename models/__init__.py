"""The mathematics of antijam, pure and I/O-free: jamming model, geometry, features, the GCN."""
