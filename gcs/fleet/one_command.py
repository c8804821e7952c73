"""One COMMAND_LONG (or COMMAND_INT) with its ACK and resends, in the shape of a transfer.

``OneCommand`` wraps the protocol package's ``CommandSender`` (ACK matched on sysid,
compid and command, so one vehicle's ACK never ends another's wait) in the shape of a
mission transfer (``start``, ``handle_message``, ``handle_timer``, ``next_timer``,
``poll_events``), so the take-off sequence, the uploader and the mode keeper run
commands and transfers alike. ``command_timeouts`` and ``transfer_timeouts`` size
resends from the vehicle's link: paced by its round-trip estimator (``gcs.protocol.rtt``,
RFC 6298, fed by every request the vehicle answered) when one is given, else fixed from a
round-trip time in seconds (the bench's baseline, tests). It used to live in the take-off
module and was imported sideways.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from gcs.protocol.command import CommandAccepted, CommandFailed, CommandSender, CommandTimeouts
from gcs.protocol.mission import TransferTimeouts
from gcs.protocol.mission_types import DIALECT as M
from gcs.protocol.rtt import RttEstimator

# sysid -> (its round-trip estimator, or a fixed RTT in s; its link's loss share each way)
LinkQuality = Callable[[int], "tuple[RttEstimator | float, float]"]

# A command's resends last at least this long (s, wall) before it counts as failed.
COMMAND_PATIENCE_S = 2.0


class OneCommand:
    """One COMMAND_LONG on its own ``CommandSender``, in the shape of a mission transfer
    (``start``, ``handle_message``, ``handle_timer``, ``next_timer``, ``poll_events``), so
    the flight sequence and the uploader run commands and transfers alike. Its final
    event is ``CommandAccepted`` or ``CommandFailed`` (progress events are dropped)."""

    def __init__(self, target_system: int, target_component: int, command: int, params: list[float],
                 own_system: int = 255, own_component: int = 190, timeouts: CommandTimeouts = CommandTimeouts(),
                 position: tuple[int, int, float] | None = None, frame: int | None = None) -> None:
        self.sender = CommandSender(own_system, own_component, timeouts)
        self.args = (target_system, target_component, command, list(params))
        self.own = (own_system, own_component)
        self.timeouts = timeouts
        self.position = position  # (lat_e7, lon_e7, alt_m): sent as COMMAND_INT (no float32 rounding)
        self.frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT if frame is None else frame  # PX4 AMSL: GLOBAL_INT

    def start(self, now: float) -> list[Any]:
        if self.position is not None:
            sysid, comp, command, params = self.args
            lat_e7, lon_e7, alt_m = self.position
            return self.sender.send_int(sysid, comp, command, now, frame=self.frame,
                                        params=params[:4], x=lat_e7, y=lon_e7, z=alt_m)
        return self.sender.send_long(*self.args, now)

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        return self.sender.handle_message(msg, now)

    def handle_timer(self, now: float) -> list[Any]:
        return self.sender.handle_timer(now)

    def next_timer(self) -> float | None:
        return self.sender.next_timer()

    def poll_events(self) -> list[Any]:
        return [e for e in self.sender.poll_events() if isinstance(e, (CommandAccepted, CommandFailed))]

    def clone(self) -> OneCommand:
        return OneCommand(*self.args, *self.own, timeouts=self.timeouts, position=self.position, frame=self.frame)


def transfer_timeouts(rtt: RttEstimator | float, loss: float) -> TransferTimeouts:
    """A mission transfer's timeouts on a link losing ``loss`` each way: paced by the
    vehicle's estimator ``rtt``, or fixed from a round-trip time ``rtt`` (s)."""
    if isinstance(rtt, RttEstimator):
        return TransferTimeouts.paced(rtt, loss)
    return TransferTimeouts.from_link(rtt, loss)


def command_timeouts(rtt: RttEstimator | float, loss: float) -> CommandTimeouts:
    """A command's timeouts on a link losing ``loss`` each way: paced by the vehicle's
    estimator ``rtt`` (``CommandTimeouts.paced``), or fixed from a round-trip time (s):

    ACK timeout and retries sized from the link (RTT in s, one-way loss share): three
    round trips plus 50 ms (0.1-1 s), and enough resends that all of them failing is
    below 1e-3, and that they last at least ``COMMAND_PATIENCE_S`` (3-20). A command is
    one frame each way, so on a jammed link a fast resend is what gets it through; the
    patience floor rides out a vehicle (or a loaded machine) that stalls for a moment."""
    if isinstance(rtt, RttEstimator):
        return CommandTimeouts.paced(rtt, loss)
    rtt = rtt if math.isfinite(rtt) and rtt >= 0 else 1.0
    p = min(max(loss if math.isfinite(loss) else 1.0, 0.0), 0.99)
    fail = 1.0 - (1.0 - p) ** 2
    ack = min(max(3.0 * rtt + 0.05, 0.1), 1.0)
    needed = 3 if fail <= 0 else math.ceil(math.log(1e-3) / math.log(fail)) - 1
    patience = math.ceil(COMMAND_PATIENCE_S / ack) - 1
    return CommandTimeouts(ack_timeout_s=ack, max_retries=min(max(needed, patience, 3), 20))
