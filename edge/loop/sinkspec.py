"""An NMEA output's configuration string, parsed: ``pty:PATH``, ``serial:DEVICE@BAUD``,
``tcp:PORT`` or ``file:PATH``. Pure (no file system, no sockets): the configuration checks it
and :func:`edge.loop.outputs.make_sink` builds the sink from the same parse."""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("pty", "serial", "tcp", "file")
SERIAL_BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
DEFAULT_SERIAL_BAUD = 9600
SPEC_FORMS = "pty:PATH, serial:DEVICE@BAUD, tcp:PORT or file:PATH"


class SinkSpecError(ValueError):
    """A configuration string that names no usable output; the message says why."""


@dataclass(frozen=True)
class SinkSpec:
    """``kind``: one of :data:`KINDS`; ``path``: the pty link, serial device or file ('' for
    tcp); ``port``: the TCP port (1..65535; 0 otherwise); ``baud``: the serial rate (0 otherwise)."""

    kind: str
    path: str = ""
    port: int = 0
    baud: int = 0


def _whole(text: str) -> int | None:
    return int(text) if text.isascii() and text.isdigit() and len(text) <= 9 else None


def parse_sink_spec(spec: str) -> SinkSpec:
    """The parse of ``spec``, or :class:`SinkSpecError`. A serial rate defaults to 9600 baud
    and must be a standard one (:data:`SERIAL_BAUDS`)."""
    if not isinstance(spec, str):
        raise SinkSpecError(f"{spec!r}: expected a string: {SPEC_FORMS}")
    kind, sep, rest = spec.partition(":")
    if kind not in KINDS or not sep:
        raise SinkSpecError(f"{spec!r}: unknown output; expected {SPEC_FORMS}")
    if any(c in rest for c in "\0\n\r"):
        raise SinkSpecError(f"{spec!r}: control characters in the {kind} target")
    if kind == "tcp":
        port = _whole(rest)
        if port is None or not 1 <= port <= 65535:
            raise SinkSpecError(f"{spec!r}: a TCP port is a whole number from 1 to 65535")
        return SinkSpec("tcp", port=port)
    if kind == "serial":
        device, at, baud_text = rest.rpartition("@") if "@" in rest else (rest, "", "")
        if not device.strip():
            raise SinkSpecError(f"{spec!r}: no serial device (serial:DEVICE@BAUD)")
        baud = _whole(baud_text) if at else DEFAULT_SERIAL_BAUD
        if baud not in SERIAL_BAUDS:
            raise SinkSpecError(f"{spec!r}: the baud after @ is one of {', '.join(map(str, SERIAL_BAUDS))}")
        return SinkSpec("serial", path=device, baud=baud)
    if not rest.strip():
        raise SinkSpecError(f"{spec!r}: no path ({kind}:PATH)")
    return SinkSpec(kind, path=rest)
