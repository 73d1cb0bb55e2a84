"""A TCP port carried between two network namespaces over a Unix socket (a file both
see), for a driver on "a machine without a Ray node": its namespace has only loopback,
and its one way to the cluster is the Ray Client port brought over.

    python port_bridge.py inside SOCK PORT    # in the cluster's namespace: SOCK -> 127.0.0.1:PORT
    python port_bridge.py outside SOCK PORT   # in the driver's: 127.0.0.1:PORT -> SOCK

Each connection is carried both ways until either side closes. Test traffic only: it
listens on 127.0.0.1 and on a socket file in the test's folder.
"""

from __future__ import annotations

import socket
import sys
import threading


def _pump(a: socket.socket, b: socket.socket) -> None:
    try:
        while data := a.recv(65536):
            b.sendall(data)
    except OSError:
        pass
    finally:
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def _carry(accepted: socket.socket, connect) -> None:
    try:
        other = connect()
    except OSError:
        accepted.close()
        return
    threading.Thread(target=_pump, args=(accepted, other), daemon=True).start()
    threading.Thread(target=_pump, args=(other, accepted), daemon=True).start()


def main(side: str, path: str, port: int) -> None:
    if side == "inside":
        server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        server.bind(path)
        connect = lambda: socket.create_connection(("127.0.0.1", port))     # noqa: E731
    else:
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", port))

        def connect():
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(path)
            return s
    server.listen(16)
    print("listening", flush=True)
    while True:
        conn, _ = server.accept()
        _carry(conn, connect)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
