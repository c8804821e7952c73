"""One module per ``antijam`` command (see gcs/cli.py)."""
