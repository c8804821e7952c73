"""Sans-IO MAVLink protocol machinery shared by the GCS and the SITL stub.

Rules for this package: state machines take messages and ``now: float`` and return
messages to send, events and the time of their next timer. Nothing here reads a clock,
opens a socket, sleeps, or imports from ``gcs`` outside ``gcs.protocol``.
"""
