"""``inproc``: a python-can bus between the buses of one process, with synchronous responders.

python-can's ``virtual`` interface deep-copies every frame into a queue per bus, and an emulated
module that answers from a thread of its own costs two thread wake-ups per SYNC round trip
(about 0.2 ms median, 0.5 ms p99 measured in the composed graph here) — time that a real module
on a 1 Mbit/s bus does not take, and that counts against the loop's sample->valve budget.

:class:`InProcessBus` is a :class:`can.BusABC` like any other, so the drivers use it unchanged
(``send``/``recv``, filters, ``shutdown``). Frames go to every other bus on the same channel
whose filters (``can_filters``) they match; a filtered-out frame is not even copied. A bus with
a *responder* (:meth:`InProcessBus.set_responder`, used by
:class:`~pam_control.canbus.devices.DeviceHost`) has each frame handed to it in the sender's
thread instead of queued: the emulated module has answered by the time ``send`` returns, as
a real module answers within the frame time. Timestamps are ``time.time()`` at send, as with
``virtual``.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import can

__all__ = ["InProcessBus", "INTERFACE"]

INTERFACE = "inproc"
_channels: dict[Any, list[InProcessBus]] = {}
_dispatch_locks: dict[Any, threading.RLock] = {}
_channels_lock = threading.Lock()


class InProcessBus(can.BusABC):
    """A bus on the in-process channel ``channel`` (any hashable name).

    Parameters
    ----------
    channel
        Channel name; buses with the same name in this process hear each other.
    receive_own_messages
        Whether this bus also receives what it sends.
    **kwargs
        Passed to :class:`can.BusABC` (e.g. ``can_filters``).
    """

    def __init__(self, channel: Any = "pam", receive_own_messages: bool = False,
                 **kwargs: Any) -> None:
        super().__init__(channel=channel, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel!r}"
        self.receive_own_messages = receive_own_messages
        self._queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self._responder: Callable[[can.Message], None] | None = None
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)
            self.dispatch_lock: threading.RLock = _dispatch_locks.setdefault(
                channel, threading.RLock())

    def set_responder(self, responder: Callable[[can.Message], None] | None) -> None:
        """Hand frames for this bus to ``responder`` in the sender's thread (None: queue).

        Responders must serialise on :attr:`dispatch_lock`, the one re-entrant lock of the
        channel: a responder that answers sends into the other responders of the channel from
        inside its own dispatch, so per-responder locks could be taken in opposite orders by two
        threads and deadlock.
        """
        self._responder = responder

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other bus of the channel (responders first-come, inline)."""
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        stamp = time.time()
        for peer in tuple(self._peers):
            if peer is self and not self.receive_own_messages:
                continue
            if peer._filters and not peer._matches_filters(msg):
                continue
            copy = can.Message(
                timestamp=stamp, arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=bytes(msg.data),
                channel=self.channel_id, is_rx=peer is not self, check=False)
            responder = peer._responder
            if responder is not None:
                responder(copy)
            else:
                peer._queue.put(copy)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        # frames are filtered in send(): what is queued already matched this bus's filters
        try:
            if timeout is None:
                return self._queue.get(), True
            if timeout <= 0:
                return self._queue.get_nowait(), True
            return self._queue.get(timeout=timeout), True
        except queue.Empty:
            return None, True

    def shutdown(self) -> None:
        """Leave the channel; frames are no longer delivered to this bus."""
        if self._open:
            self._open = False
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(self.channel_id, None)
                    _dispatch_locks.pop(self.channel_id, None)
        super().shutdown()
