"""A python-can bus between processes of one machine over AF_UNIX datagram sockets (no IP at all).

``open_bus("unix:/path/dir")``: every bus instance on the same directory sees every frame the others
send, never its own (no echo), in each sender's order -- a local stand-in for one CAN bus that needs no
network stack, no namespace and no privileges. Frames travel as python-can's ``udp_multicast`` does it
(msgpack of arbitration id, flags, dlc, data, timestamp); the payload bytes are the cantools-encoded
ones, untouched.

Why one inbox socket per (receiver, sender) pair rather than one socket per instance: Linux caps the
receive queue of an AF_UNIX datagram socket at ``net.unix.max_dgram_qlen`` datagrams (10 by default)
unless the receiving socket is *connected* to the sender. The bench sends 24 status frames in a burst
and the host drains them once per cycle, so a plain socket would block or drop the sender every cycle.
So each instance ``M`` binds ``M.s`` (it sends from that socket) and, for each peer ``P`` it finds,
binds an inbox ``M.P.i`` connected to ``P.s``; ``P`` sends each frame to every ``*.P.i``. Datagrams are
then limited only by the sender's socket buffer (raised to 4 MiB: thousands of frames).

Peers are found by listing the directory when its mtime changes (checked at most every
``REFRESH_S``) and at least every ``RELIST_S`` (directory mtimes can be coarser than the gap between
two creations). A peer whose files vanish, or whose socket refuses a frame, is dropped; shutdown
closes every socket and removes this instance's files.

``fileno()`` is an epoll descriptor over every inbox, readable whenever one of them holds a frame, so
python-can's ``Notifier`` with an asyncio loop watches the bus with ``loop.add_reader`` in the loop's
own thread instead of starting a reader thread. The peer bookkeeping is guarded by a lock all the same:
a reader thread (a ``Notifier`` without a loop) and a sender must not open one inbox twice.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import secrets
import select
import socket
import threading
import time
from pathlib import Path
from typing import Any

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

REFRESH_S = 0.005  # look at the directory's mtime at most this often
RELIST_S = 0.5  # and list it at least this often
SNDBUF_BYTES = 4 << 20
_SUN_PATH_MAX = 107  # sockaddr_un.sun_path minus the terminating NUL
_ids = itertools.count()


class UnixDatagramBus(can.BusABC):
    """One node on a directory-backed local bus (``channel`` = the directory; created if missing)."""

    def __init__(self, channel: Any = None, receive_own_messages: bool = False, **kwargs: Any) -> None:
        if not channel:
            raise can.CanInitializationError("unix bus: expected a directory as the channel (unix:/tmp/bus)")
        if receive_own_messages:
            raise can.CanInitializationError("unix bus: receive_own_messages is not supported")
        self.dir = Path(str(channel))
        self.me = f"{os.getpid():x}{next(_ids)}{secrets.token_hex(2)}"
        longest = self.dir / f"{self.me}.{self.me}x.i"
        if len(os.fsencode(longest)) > _SUN_PATH_MAX:
            raise can.CanInitializationError(
                f"unix bus: directory {self.dir} is too long for a socket path (keep it under ~80 bytes)")
        self.dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.channel_info = f"unix:{self.dir}"
        self.tx_dropped = 0  # frames a peer could not take (its sender buffer full): like a lost frame
        self._path = self.dir / f"{self.me}.s"
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            with contextlib.suppress(OSError):
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF_BYTES)
            self._sock.bind(str(self._path))
            self._sock.setblocking(False)
        except OSError as exc:
            self._sock.close()
            raise can.CanInitializationError(f"unix bus: cannot bind {self._path}: {exc}") from None
        self._epoll = select.epoll()  # fileno(): readable when any inbox holds a frame
        self._lock = threading.RLock()
        self._inboxes: dict[str, socket.socket] = {}  # peer id -> our socket connected to its .s
        self._targets: dict[str, str] = {}  # peer id -> its inbox path for our frames
        self._dead: set[str] = set()  # file names that refused us; skipped until they vanish
        self._mtime = -1
        self._checked = self._listed = -1e9
        self._rr = 0
        self._closed = False
        super().__init__(channel=channel, **kwargs)
        self._refresh(force=True)

    # -- peers -------------------------------------------------------------------------------------
    def _refresh(self, force: bool = False) -> None:
        with self._lock:
            self._refresh_locked(force)

    def _refresh_locked(self, force: bool) -> None:
        now = time.monotonic()
        if not force and now - self._checked < REFRESH_S:
            return
        self._checked = now
        try:
            mtime = os.stat(self.dir).st_mtime_ns
        except OSError:
            return  # the directory went away: keep what we have, sends will drop the peers
        if not force and mtime == self._mtime and now - self._listed < RELIST_S:
            return
        self._mtime, self._listed = mtime, now
        try:
            names = set(os.listdir(self.dir))
        except OSError:
            return
        self._dead &= names
        mains = {n[:-2] for n in names if n.endswith(".s") and n not in self._dead} - {self.me}
        for peer in list(self._inboxes):
            if peer not in mains:
                self._close_inbox(peer)
        for peer in mains - set(self._inboxes):
            self._open_inbox(peer)
        suffix = f".{self.me}.i"
        self._targets = {}
        for n in names:
            if n.endswith(suffix) and n not in self._dead:
                peer = n[: -len(suffix)]
                if peer in mains:
                    self._targets[peer] = str(self.dir / n)

    def _open_inbox(self, peer: str) -> None:
        path = self.dir / f"{self.me}.{peer}.i"
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
            sock.bind(str(path))
            sock.connect(str(self.dir / f"{peer}.s"))
            sock.setblocking(False)
        except OSError:  # a stale file of a process that died without cleaning up
            sock.close()
            with contextlib.suppress(OSError):
                path.unlink()
            self._dead.add(f"{peer}.s")
            return
        self._inboxes[peer] = sock
        self._epoll.register(sock.fileno(), select.EPOLLIN)

    def _close_inbox(self, peer: str) -> None:
        sock = self._inboxes.pop(peer)
        with contextlib.suppress(OSError, ValueError):
            self._epoll.unregister(sock.fileno())
        sock.close()
        with contextlib.suppress(OSError):
            (self.dir / f"{self.me}.{peer}.i").unlink()
        self._targets.pop(peer, None)

    def wait_for_peers(self, count: int, timeout_s: float) -> bool:
        """Block until ``count`` peers can receive our frames; False after ``timeout_s``.

        Why: frames sent before a peer has made its inbox for us are not delivered (a node that
        joins a bus misses what went before); a caller that must not lose its first frames waits here.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            self._refresh(force=True)
            if len(self._targets) >= count:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(REFRESH_S)

    @property
    def peers(self) -> list[str]:
        """Ids of the instances this one currently sends to (for tests and diagnostics)."""
        return sorted(self._targets)

    # -- python-can ---------------------------------------------------------------------------------
    def fileno(self) -> int:
        return self._epoll.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send to every peer's inbox; a peer that is gone is dropped, one that is full loses the frame.

        Never blocks: a CAN node does not wait for a slow receiver either, and the host's cycle must not.
        """
        if self._closed:
            raise can.CanOperationError("unix bus: send on a closed bus")
        self._refresh()
        if not msg.timestamp:
            msg.timestamp = time.time()
        data = pack_message(msg)
        for peer, path in list(self._targets.items()):
            try:
                self._sock.sendto(data, path)
            except BlockingIOError:
                self.tx_dropped += 1
            except OSError:  # gone (ENOENT), refused (ECONNREFUSED, EPERM): drop the peer
                with self._lock:
                    self._targets.pop(peer, None)
                    self._dead.add(os.path.basename(path))
                    if peer in self._inboxes:
                        self._close_inbox(peer)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._refresh()
        with self._lock:
            socks = list(self._inboxes.values())
        n = len(socks)
        for k in range(n):  # drain without a select first: the common case is a queue with frames
            sock = socks[(self._rr + k) % n]
            try:
                data = sock.recv(4096)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                continue  # a peer that closed: the next refresh drops it
            self._rr = (self._rr + k + 1) % n
            return self._unpack(data), False
        if timeout is not None and timeout <= 0:
            return None, False
        # Wait at most REFRESH_S-ish at a time so that peers appearing meanwhile get an inbox;
        # BusABC.recv calls again with the time left.
        wait = 0.02 if timeout is None else min(timeout, 0.02)
        if socks:
            with contextlib.suppress(OSError, ValueError):
                select.select(socks, [], [], wait)
        else:
            time.sleep(wait)
        return None, False

    def _unpack(self, data: bytes) -> can.Message:
        msg = unpack_message(data, check=False)
        msg.is_rx = True
        msg.channel = self.channel_info
        if not msg.timestamp:
            msg.timestamp = time.time()
        return msg

    def shutdown(self) -> None:
        if self._closed:
            return
        self._closed = True
        with self._lock:
            for peer in list(self._inboxes):
                self._close_inbox(peer)
        self._epoll.close()
        self._sock.close()
        with contextlib.suppress(OSError):
            self._path.unlink()
        super().shutdown()
