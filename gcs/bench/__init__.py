"""``antijam bench``: one module per benchmark, each measured against a baseline in the same run.

``tick`` (control tick latency), ``ingest`` (MAVLink receive rate against bare pymavlink),
``upload`` (mission upload through a lossy relay against the round-trip floor),
``fanout`` (zenoh publish rate and latency), ``simspeed`` (the stub's simulated seconds
per wall second); ``report`` turns their results into the Markdown table. Helper
processes (``sender``, ``subscriber``) are run with ``python -m gcs.bench.<name>``.
"""
