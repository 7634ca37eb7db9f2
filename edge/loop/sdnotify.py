"""systemd's notification protocol (sd_notify), without a dependency: one datagram per message
to the socket named by ``$NOTIFY_SOCKET`` (a path, or '@' for the abstract namespace). Outside
systemd (no such variable) every call does nothing."""

from __future__ import annotations

import os
import socket
from collections import deque


class Notifier:
    def __init__(self, environ=os.environ):
        self.address = environ.get("NOTIFY_SOCKET")
        usec = environ.get("WATCHDOG_USEC")
        pid = environ.get("WATCHDOG_PID")
        watched = usec is not None and (pid is None or pid == str(os.getpid()))
        self.watchdog_s = int(usec) / 1e6 if watched and usec.isdigit() else None
        self.sent: deque = deque(maxlen=50)     # the last messages, for tests and status

    @property
    def enabled(self) -> bool:
        return bool(self.address)

    def notify(self, message: str) -> bool:
        if not self.address:
            return False
        address = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
                sock.setblocking(False)          # never stall the loop on a full notification queue
                sock.connect(address)
                sock.sendall(message.encode())
        except OSError:
            return False
        self.sent.append(message)
        return True

    def ready(self, status: str) -> bool:
        return self.notify(f"READY=1\nSTATUS={status}")

    def status(self, status: str) -> bool:
        return self.notify(f"STATUS={status}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str = "stopping") -> bool:
        return self.notify(f"STOPPING=1\nSTATUS={status}")
