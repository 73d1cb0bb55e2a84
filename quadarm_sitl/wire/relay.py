"""A relay out of the pair's private network namespace (quadarm_sitl.wire.pair): in the
host's namespace, one end of an AF_UNIX datagram socketpair made before the re-execution
(`inner`, a descriptor passed down to the simulator) and a thread that reads the other end
(`outer`) and any other socket it watches, handing each datagram to that socket's handler.

Its users: the ground station's relay (quadarm_sitl.wire.pair.GcsRelay, to and from
127.0.0.1:PORT) and the live view's (quadarm_sitl.flightlog.live.LiveRelay, to a Foxglove
server in this process). Nothing waits: every socket is non-blocking, and a handler drops
what finds no room.
"""

from __future__ import annotations

import select
import socket
import threading
from typing import Callable

MAX_DATAGRAM = 1 << 20         # bytes read at once: more than an AF_UNIX datagram can hold
WAKE_EVERY_S = 0.2             # the thread looks at its stop flag this often

# A datagram and the address it came from (None on the socketpair: only its peer sends)
Handler = Callable[[bytes, object], None]


class SocketpairRelay:
    """The socketpair and the relay's thread; `watch` the sockets, then `start`."""

    def __init__(self, name: str):
        self.inner, self.outer = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._handlers: dict[socket.socket, Handler] = {}
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True, name=name)

    def watch(self, sock: socket.socket, handler: Handler) -> None:
        """Hand every datagram `sock` receives to `handler`; the relay closes it."""
        sock.setblocking(False)
        self._handlers[sock] = handler

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                ready = select.select(list(self._handlers), [], [], WAKE_EVERY_S)[0]
            except (OSError, ValueError):          # closed
                return
            for sock in ready:
                self._drain(sock)

    def _drain(self, sock: socket.socket) -> None:
        """Every datagram waiting on `sock`, to its handler."""
        handler = self._handlers[sock]
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:         # UDP: nobody listens there (yet)
                continue
            except OSError:                        # closed
                return
            handler(data, addr or None)

    def close(self) -> None:
        self._stop = True
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for sock in {self.inner, self.outer, *self._handlers}:
            sock.close()
