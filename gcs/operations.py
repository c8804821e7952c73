"""Operator commands applied to the running service (set target, hold, resume, abort).

Placeholder: ``attach_operator`` returns None (operator commands off) until the
service side of ``gcs.operator.OperatorChannel`` is built here.
"""
from __future__ import annotations

from typing import Any


def attach_operator(svc: Any, session: Any) -> Any:
    """An object with ``poll(now) -> [(sysid, msg)]`` and ``close()``, or None when off."""
    return None
