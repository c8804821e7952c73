"""``python -m gcs.cli``: the same entry point as the ``antijam`` console script."""
from __future__ import annotations

import sys

from gcs.cli import main

sys.exit(main())
