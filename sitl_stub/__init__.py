"""The SITL stub: simulated vehicles behind jammer-degraded MAVLink links."""
