"""The MAVLink mission protocol, both sides, sans-IO: one import for users.

``MissionServer`` is the vehicle side (the SITL stub runs one per vehicle);
``MissionUpload``, ``MissionDownload``, ``MissionClear`` and ``MissionSetCurrent`` are
ground-station transfers (``mission_client``; their timeouts, events and shared base
machine in ``mission_transfer``). Items, the QGC WPL 110 format and the dialect live in
``mission_types``. See each module's header for its rules.
"""
from __future__ import annotations

from gcs.protocol.mission_client import MissionClear, MissionDownload, MissionSetCurrent, MissionUpload
from gcs.protocol.mission_transfer import (
    ClearCompleted, ClearFailed, DownloadCompleted, DownloadFailed, SetCurrentCompleted, SetCurrentFailed,
    TransferEvent, TransferTimeouts, UploadCompleted, UploadFailed,
)
from gcs.protocol.mission_server import (
    REREQUEST_S,
    UPLOAD_CANCEL_S,
    CurrentSet,
    MissionCleared,
    MissionServer,
    MissionUploadCancelled,
    MissionUploaded,
    ServerEvent,
)
from gcs.protocol.mission_types import (
    DIALECT,
    MissionItem,
    WplError,
    dump_wpl,
    load_wpl,
    renumber,
    result_name,
    waypoint,
)

__all__ = [
    "DIALECT", "MissionItem", "WplError", "dump_wpl", "load_wpl", "renumber", "result_name", "waypoint",
    "MissionServer", "MissionUploaded", "MissionCleared", "CurrentSet", "MissionUploadCancelled",
    "ServerEvent", "REREQUEST_S", "UPLOAD_CANCEL_S",
    "MissionUpload", "MissionDownload", "MissionClear", "MissionSetCurrent", "TransferTimeouts",
    "TransferEvent", "UploadCompleted", "UploadFailed", "DownloadCompleted", "DownloadFailed",
    "ClearCompleted", "ClearFailed", "SetCurrentCompleted", "SetCurrentFailed",
]
