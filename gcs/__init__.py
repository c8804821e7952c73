"""The antijam ground-control service: MAVLink links, swarm state, estimation, planning, fan-out, CLI."""
