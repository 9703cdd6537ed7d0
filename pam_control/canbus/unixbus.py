"""``pam_unix``: a CAN bus between processes of one machine over Unix-domain sockets.

python-can's ``virtual`` bus and pam_control's ``inproc`` bus connect buses of one process
only, this machine has no SocketCAN ``vcan`` module, and python-can's ``udp_multicast`` bus
sends onto the network. :class:`UnixSocketBus` is a :class:`can.BusABC` that lets the fake rig
run as a process of its own next to ``ros2 run`` drivers, without a broker and without
leaving the machine:

* every bus of channel ``C`` listens on a ``SOCK_SEQPACKET`` Unix socket (reliable, ordered,
  message-preserving) in the channel directory ``$PAM_CAN_DIR/C`` (default
  ``$XDG_RUNTIME_DIR/pam_can/C``, else ``/tmp/pam_can-<uid>/C``; mode 0700), named
  ``<pid>-<n>.sock``;
* ``send`` writes the frame on a connection to every other socket of the directory (CAN
  broadcast; connections are made on first use). The peer list is re-read when the directory
  changes (its mtime), so buses join and leave at any time; a peer that is gone
  (``ECONNREFUSED``: nobody listens, a killed process's leftover) is removed; a peer that does
  not read loses frames once about 1 MiB is queued for it (:attr:`UnixSocketBus.dropped`, an
  overrun). Datagram sockets were tried first: Linux queues only ``net.unix.max_dgram_qlen``
  (10 here) datagrams per socket, fewer than a driver receives between two reads;
* ``recv`` waits on the bus's connections; filters (``can_filters``) are applied by
  :class:`can.BusABC` as for any software-filtered interface.

A frame is 20 bytes on the socket (:data:`FRAME`): the sender's ``time.time()``, the
identifier, flags (extended, remote, error), DLC and 8 data bytes (classic CAN only).

Selecting it: installed (``pip``/``colcon``), ``setup.py`` registers it as the python-can
interface ``pam_unix`` (entry point group ``can.interface``), so the drivers' existing
``can.interface:=pam_unix can.channel:=pam0`` opens it through :func:`can.Bus`. Nothing here
imports rclpy.
"""

from __future__ import annotations

import collections
import itertools
import os
import select
import socket
import struct
import tempfile
import time
from pathlib import Path
from typing import Any

import can

__all__ = ["FRAME", "INTERFACE", "UnixSocketBus", "channel_dir"]

INTERFACE = "pam_unix"
"""python-can interface name (``can.interface`` entry point of setup.py)."""
FRAME = struct.Struct("<dIBB8s")
"""Wire format: timestamp [s, time.time()], arbitration id, flags, DLC, data (padded to 8)."""
_EXTENDED, _REMOTE, _ERROR = 1, 2, 4
_counter = itertools.count()


def channel_dir(channel: str) -> Path:
    """Directory of a channel's sockets (see the module docstring); an absolute path is used as is.

    Raises
    ------
    ValueError
        An empty channel or one with a path separator that is not absolute.
    """
    name = str(channel).strip()
    if not name:
        raise ValueError("pam_unix channel must be a non-empty name")
    if os.path.isabs(name):
        return Path(name)
    if os.sep in name or name in (".", ".."):
        raise ValueError(f"pam_unix channel must be a plain name or an absolute path: {name!r}")
    base = os.environ.get("PAM_CAN_DIR") or (
        os.path.join(os.environ["XDG_RUNTIME_DIR"], "pam_can")
        if os.environ.get("XDG_RUNTIME_DIR")
        else os.path.join(tempfile.gettempdir(), f"pam_can-{os.getuid()}"))
    return Path(base) / name


class UnixSocketBus(can.BusABC):
    """A bus on the machine-local channel ``channel`` (module docstring).

    Parameters
    ----------
    channel
        Channel name (or an absolute directory); buses with the same channel hear each other,
        across processes.
    receive_own_messages
        Whether this bus also receives what it sends.
    send_buffer
        ``SO_SNDBUF`` of each outgoing connection [bytes]: how much may wait for a peer that
        does not read before its frames are dropped.
    **kwargs
        Passed to :class:`can.BusABC` (``can_filters``); ``bitrate`` and other adapter
        options are accepted and ignored.
    """

    def __init__(self, channel: Any = "pam0", receive_own_messages: bool = False,
                 send_buffer: int = 1 << 20, **kwargs: Any) -> None:
        kwargs.pop("bitrate", None)
        self._dir = channel_dir(channel)
        self._dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        self.channel_info = f"pam_unix channel {str(channel)!r} ({self._dir})"
        self._path = self._dir / f"{os.getpid()}-{next(_counter)}.sock"
        self._listen = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._listen.bind(str(self._path))
            self._listen.listen(128)
        except OSError as exc:
            self._listen.close()
            raise can.CanInitializationError(f"cannot listen on {self._path}: {exc}") from exc
        self._listen.setblocking(False)
        self.receive_own_messages = receive_own_messages
        self.send_buffer = send_buffer
        self.dropped = 0
        self.sent = 0
        self._peers: list[str] = []
        self._out: dict[str, socket.socket] = {}
        self._in: list[socket.socket] = []
        self._own: collections.deque[bytes] = collections.deque()
        self._next_in = 0
        self._dir_mtime = -1
        self._open = True
        super().__init__(channel=channel, **kwargs)

    # --- peers -------------------------------------------------------------------------
    def _refresh_peers(self) -> None:
        try:
            mtime = os.stat(self._dir).st_mtime_ns
        except FileNotFoundError:
            mtime = -2
        if mtime == self._dir_mtime:
            return
        self._dir_mtime = mtime
        own = str(self._path)
        self._peers = [str(p) for p in self._dir.glob("*.sock") if str(p) != own] \
            if mtime != -2 else []
        for gone in set(self._out) - set(self._peers):
            self._out.pop(gone).close()

    def _connection(self, peer: str) -> socket.socket | None:
        conn = self._out.get(peer)
        if conn is not None:
            return conn
        conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.send_buffer)
            conn.connect(peer)
        except (ConnectionRefusedError, FileNotFoundError):
            conn.close()
            self._forget(peer)  # nobody listens there any more: a dead process's leftover
            return None
        except OSError:
            conn.close()
            return None
        conn.setblocking(False)
        self._out[peer] = conn
        return conn

    def _forget(self, peer: str) -> None:
        try:
            os.unlink(peer)
        except OSError:
            pass
        if peer in self._peers:
            self._peers.remove(peer)

    # --- python-can interface ------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Broadcast ``msg`` to every other bus of the channel (never blocks)."""
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        if msg.is_fd or msg.dlc > 8:
            raise can.CanOperationError("pam_unix carries classic CAN frames only (DLC <= 8)")
        flags = ((_EXTENDED if msg.is_extended_id else 0)
                 | (_REMOTE if msg.is_remote_frame else 0)
                 | (_ERROR if msg.is_error_frame else 0))
        frame = FRAME.pack(time.time(), msg.arbitration_id, flags, msg.dlc, bytes(msg.data))
        self._refresh_peers()
        for peer in tuple(self._peers):
            conn = self._connection(peer)
            if conn is None:
                continue
            try:
                conn.send(frame, socket.MSG_NOSIGNAL)
            except BlockingIOError:
                self.dropped += 1
            except OSError:  # the peer closed (EPIPE, ECONNRESET): reconnect next time
                self._out.pop(peer, None)
                conn.close()
        if self.receive_own_messages:
            self._own.append(frame)
        self.sent += 1

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self._listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                raise can.CanOperationError(f"pam_unix accept failed: {exc}") from exc
            conn.setblocking(False)
            self._in.append(conn)

    def _read_one(self) -> bytes | None:
        """One frame from any connection (round robin), or None if none is waiting."""
        if self._own:
            return self._own.popleft()
        n = len(self._in)
        for k in range(n):
            i = (self._next_in + k) % n
            conn = self._in[i]
            try:
                data = conn.recv(FRAME.size)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:  # the peer left
                conn.close()
                del self._in[i]
                self._next_in = 0
                return self._read_one()
            self._next_in = (i + 1) % max(len(self._in), 1)
            return data
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self._accept()
            data = self._read_one()
            if data is not None:
                return self._decode(data), False
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0.0:
                return None, False
            try:
                select.select([self._listen, *self._in], [], [], wait)
            except (OSError, ValueError) as exc:  # closed under us by shutdown()
                raise can.CanOperationError(f"pam_unix receive failed: {exc}") from exc

    def _decode(self, data: bytes) -> can.Message | None:
        if len(data) != FRAME.size:
            return None
        stamp, can_id, flags, dlc, payload = FRAME.unpack(data)
        return can.Message(
            timestamp=stamp, arbitration_id=can_id, is_extended_id=bool(flags & _EXTENDED),
            is_remote_frame=bool(flags & _REMOTE), is_error_frame=bool(flags & _ERROR),
            dlc=dlc, data=None if flags & _REMOTE else payload[:dlc],
            channel=self.channel_info, is_rx=True, check=False)

    def shutdown(self) -> None:
        """Leave the channel: close every connection and remove the socket file."""
        if self._open:
            self._open = False
            for conn in (*self._out.values(), *self._in, self._listen):
                conn.close()
            self._out.clear()
            self._in.clear()
            try:
                os.unlink(self._path)
            except OSError:
                pass
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        return [{"interface": INTERFACE, "channel": "pam0"}]
