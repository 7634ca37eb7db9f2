"""Where emitted NMEA goes: a pseudo-terminal, a serial port, TCP clients, a file.

Every sink takes one whole epoch per ``write`` and never blocks the caller: a consumer
that does not keep up loses old data, never the newest epoch, and every loss is counted
in ``dropped`` and, by its reason, in ``drops``. A GPS consumer is better served by a fresh
fix than by a backlog.
"""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import socket
import termios
import threading
import time
import tty
from pathlib import Path

import serial

from .budget import wire_time_s

log = logging.getLogger(__name__)


class Sink:
    """Base class: ``write(epoch_bytes) -> bool``, ``close()``, counters."""

    name = "sink"

    def __init__(self) -> None:
        self.epochs = 0
        self.dropped = 0
        self.drops: dict[str, int] = {}

    def _drop(self, reason: str) -> None:
        """Count one lost epoch (or, for TCP, one disconnected client) under ``reason``."""
        self.dropped += 1
        self.drops[reason] = self.drops.get(reason, 0) + 1

    def write(self, data: bytes) -> bool:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.name


class PtySink(Sink):
    """A pseudo-terminal whose slave side is linked at ``link_path`` for local consumers
    (gpsd, a ROS nmea driver, ``cat``). The link is replaced atomically and removed on
    close; an existing file that is not a symlink is never overwritten.

    The slave end is held open here too, so that the device stays valid between
    consumers and stale data can be discarded when nobody reads: if more than
    ``max_backlog_bytes`` wait unread, they are flushed before the next epoch. The
    kernel reports at most 4095 waiting bytes (its line discipline's buffer), so the
    limit must stay below that; 2048 is about 7 epochs at 300 bytes.
    """

    name = "pty"

    def __init__(self, link_path: str | os.PathLike, max_backlog_bytes: int = 2048):
        super().__init__()
        if not 0 < max_backlog_bytes < 4095:
            raise ValueError("max_backlog_bytes must be between 1 and 4094")
        self.link_path = Path(link_path)
        self.max_backlog_bytes = max_backlog_bytes
        if self.link_path.exists() and not self.link_path.is_symlink():
            raise FileExistsError(f"{self.link_path} exists and is not a symlink; not replacing it")
        self._master, self._slave = os.openpty()
        self._closed = False
        try:
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            self.device = os.ttyname(self._slave)
            tmp = self.link_path.with_name(f".{self.link_path.name}.{os.getpid()}.tmp")
            if tmp.is_symlink():
                tmp.unlink()
            os.symlink(self.device, tmp)
            os.replace(tmp, self.link_path)
        except OSError:
            os.close(self._master)
            os.close(self._slave)
            raise

    def backlog(self) -> int:
        """Bytes written but not yet read by any consumer."""
        buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def write(self, data: bytes) -> bool:
        if self._closed:
            self._drop("closed")
            return False
        if self.backlog() > self.max_backlog_bytes:
            termios.tcflush(self._slave, termios.TCIFLUSH)
            self._drop("unread")
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        if n < len(data):
            # Part of the epoch may sit in the queue: discard everything, send it whole.
            termios.tcflush(self._slave, termios.TCIFLUSH)
            self._drop("unread")
            try:
                n = os.write(self._master, data)
            except BlockingIOError:
                n = 0
            if n < len(data):               # not even an empty queue takes it whole
                termios.tcflush(self._slave, termios.TCIFLUSH)
                self._drop("no_room")
                return False
        self.epochs += 1
        return True

    def close(self, drain_s: float = 0.5) -> None:
        """Remove the link and close, after up to ``drain_s`` for a consumer to read
        what is still queued (closing a pseudo-terminal discards it)."""
        if self._closed:
            return
        deadline = time.monotonic() + drain_s
        quiet = 0  # the kernel moves written bytes to the reader's queue a moment later
        while quiet < 2 and time.monotonic() < deadline:
            quiet = quiet + 1 if self.backlog() == 0 else 0
            time.sleep(0.02)
        self._closed = True
        try:
            if self.link_path.is_symlink() and os.readlink(self.link_path) == self.device:
                self.link_path.unlink()
        finally:
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass

    def describe(self) -> str:
        return f"pty {self.link_path} -> {self.device}"


class SerialSink(Sink):
    """A real serial port (a UART wired to an autopilot's GPS input), written by its own thread
    so that ``write`` never blocks and the line carries neither half epochs nor a backlog.

    ``write`` puts the epoch in a one-epoch slot. The thread writes the slot's epoch whole, then
    waits while it is on the wire (its bytes at ``baud / 10`` B/s, and until the kernel's output
    queue is empty) before it takes the next. An epoch still in the slot when a newer one comes is
    the oldest: it is dropped (``superseded``), never the newest. A port that vanishes (USB
    unplug) is reopened with backoff; epochs meanwhile are dropped (``port_down``).
    """

    name = "serial"

    def __init__(self, port: str, baud: int, write_timeout_s: float = 1.0, max_backoff_s: float = 2.0):
        super().__init__()
        self.port, self.baud = port, baud
        self.write_timeout_s = write_timeout_s
        self.max_backoff_s = max_backoff_s
        self._serial: serial.Serial | None = None
        self._backoff = 0.1
        self._retry_at = 0.0
        self._open()
        if self._serial is None:
            raise serial.SerialException(f"cannot open {port}")
        self._cond = threading.Condition()
        self._slot: bytes | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=f"nmea-out {port}", daemon=True)
        self._thread.start()

    def _open(self) -> None:
        try:
            self._serial = serial.Serial(self.port, self.baud, write_timeout=self.write_timeout_s)
            self._backoff = 0.1
        except (serial.SerialException, OSError) as exc:
            self._serial = None
            self._retry_at = time.monotonic() + self._backoff
            self._backoff = min(self._backoff * 2, self.max_backoff_s)
            log.warning("serial output %s unavailable: %s", self.port, exc)

    def write(self, data: bytes) -> bool:
        with self._cond:
            if self._closing:
                self._drop("closed")
                return False
            if self._slot is not None:
                self._drop("superseded")
            self._slot = data
            self._cond.notify()
            return self._serial is not None or time.monotonic() >= self._retry_at

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._slot is None and not self._closing:
                    self._cond.wait()
                if self._slot is None:
                    return
                data, self._slot = self._slot, None
            try:
                self._send(data)
            except Exception as exc:              # noqa: BLE001 - the thread must outlive any port error
                log.warning("serial output %s failed: %s", self.port, exc)
                self._down()
                self._lost("port_down")

    def _lost(self, reason: str) -> None:
        with self._cond:                      # write() counts from the caller's thread
            self._drop(reason)

    def _down(self) -> None:
        """Close the port after an error; it is opened again after the backoff."""
        if self._serial is not None:
            try:
                self._serial.close()
            except Exception:                     # noqa: BLE001 - a vanished adapter may fail to close
                pass
        self._serial = None
        self._retry_at = time.monotonic() + self._backoff

    def _send(self, data: bytes) -> None:
        if self._serial is None and time.monotonic() >= self._retry_at:
            self._open()
        if self._serial is None:
            self._lost("port_down")
            return
        start = time.monotonic()
        try:
            self._serial.write(data)
        except serial.SerialTimeoutException:     # the line is stalled (flow control): start clean
            self._serial.reset_output_buffer()
            self._lost("write_timeout")
            return
        except (serial.SerialException, OSError) as exc:
            log.warning("serial output %s lost: %s", self.port, exc)
            self._down()
            self._lost("port_down")
            return
        self.epochs += 1
        on_wire = start + wire_time_s(len(data), self.baud)
        deadline = on_wire + self.write_timeout_s
        while True:
            now = time.monotonic()
            try:
                queued = self._serial.out_waiting
            except (serial.SerialException, OSError):
                queued = 0
            if (now >= on_wire and queued == 0) or now >= deadline:
                return
            time.sleep(min(max(on_wire - now, 0.0), 0.05) or 0.005)

    def close(self, drain_s: float = 0.5) -> None:
        """Stop after the epoch in the slot is on the wire (at most ``drain_s``), then close."""
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(drain_s)
        with self._cond:
            if self._slot is not None:
                self._slot = None
                self._drop("closed")
        if self._serial is not None and not self._thread.is_alive():
            self._serial.close()

    def describe(self) -> str:
        return f"serial {self.port} at {self.baud} baud"


class TcpSink(Sink):
    """A TCP server that sends every epoch to each connected client, like a networked
    GPS (gpsd reads it as ``tcp://host:port``). Bound to 127.0.0.1 unless told
    otherwise. A client that cannot take a whole epoch at once is disconnected."""

    name = "tcp"

    def __init__(self, port: int, host: str = "127.0.0.1"):
        super().__init__()
        self._server = socket.create_server((host, port), reuse_port=False)
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self._clients: list[socket.socket] = []
        self.clients_served = 0
        self._closed = False

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ECONNABORTED, EMFILE...: try again next epoch
                log.warning("tcp accept failed: %s", exc)
                return
            client.setblocking(False)
            self._clients.append(client)
            self.clients_served += 1

    def write(self, data: bytes) -> bool:
        if self._closed:
            self._drop("closed")
            return False
        self._accept()
        kept = []
        for client in self._clients:
            try:
                sent = client.send(data)
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EPIPE, errno.ECONNRESET):
                    log.warning("tcp client error: %s", exc)
                sent = -1
            if sent == len(data):
                kept.append(client)
            else:
                self._drop("slow_client")
                client.close()
        self._clients = kept
        self.epochs += 1
        return True

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def close(self) -> None:
        self._closed = True
        for client in self._clients:
            client.close()
        self._clients = []
        self._server.close()

    def describe(self) -> str:
        return f"tcp {self.host}:{self.port}"


class FileSink(Sink):
    """Append every epoch to a file (a recording of what was sent)."""

    name = "file"

    def __init__(self, path: str | os.PathLike):
        super().__init__()
        self.path = Path(path)
        self._handle = open(self.path, "ab")

    def write(self, data: bytes) -> bool:
        self._handle.write(data)
        self._handle.flush()
        self.epochs += 1
        return True

    def close(self) -> None:
        self._handle.close()

    def describe(self) -> str:
        return f"file {self.path}"
