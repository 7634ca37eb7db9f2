"""Helpers shared by the commands: stop signals, JSON output, sinks from options, extras.

Nothing here imports more than the standard library at import time: each command imports
what it needs inside its handler, so ``edge --help`` loads no tool, simulator or trainer.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from firmware_bridge.nmea_out.sinks import Sink

# The top-level modules each optional extra brings (pyproject.toml's optional-dependencies).
EXTRA_MODULES = {
    "tools": ("matplotlib", "PIL"),
    "sim": ("matplotlib",),
    "train": ("torch", "onnx", "matplotlib", "PIL"),
    "mapping": ("pycolmap",),
}


class MissingExtra(Exception):
    """A command's optional extra is not installed; ``edge`` prints this one line and exits 2."""


@contextlib.contextmanager
def needs_extra(command: str, *extras: str):
    """Around a command's imports: a missing package of one of ``extras`` becomes one line
    naming the extra to install (MissingExtra), not a traceback. Other missing modules
    are bugs and stay errors."""
    try:
        yield
    except ModuleNotFoundError as exc:
        top = (exc.name or "").partition(".")[0]
        if not any(top in EXTRA_MODULES[e] for e in extras):
            raise
        names = " and ".join(f"'{e}'" for e in extras)
        raise MissingExtra(f"{command} needs the {names} extra{'s' if len(extras) > 1 else ''}: "
                           f"pip install 'edge[{','.join(extras)}]' (no module named {exc.name!r})") from None


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so that services end cleanly with status 0."""
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def print_json(obj) -> None:
    print(json.dumps(obj, default=_jsonable), flush=True)


def _jsonable(value):
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "isoformat"):
        return value.isoformat()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def add_sink_options(parser) -> None:
    out = parser.add_argument_group("outputs (at least one)")
    out.add_argument("--pty", metavar="PATH", help="create a pseudo-terminal and link its device at PATH")
    out.add_argument("--serial", metavar="PORT", help="write to a serial port")
    out.add_argument("--baud", type=int, default=9600, help="serial baud rate (default 9600)")
    out.add_argument("--tcp", type=int, metavar="PORT", help="serve TCP clients on PORT")
    out.add_argument("--bind", default="127.0.0.1", help="TCP address to bind (default 127.0.0.1)")
    out.add_argument("--record", metavar="FILE", help="also append everything sent to FILE")


def build_sinks(args) -> list[Sink]:
    from firmware_bridge.nmea_out.sinks import FileSink, PtySink, SerialSink, TcpSink

    sinks: list[Sink] = []
    try:
        if args.pty:
            sinks.append(PtySink(args.pty))
        if args.serial:
            sinks.append(SerialSink(args.serial, args.baud))
        if args.tcp is not None:
            sinks.append(TcpSink(args.tcp, args.bind))
        if args.record:
            sinks.append(FileSink(args.record))
    except Exception:
        for sink in sinks:
            sink.close()
        raise
    if not sinks:
        raise ValueError("give at least one output: --pty PATH, --serial PORT, --tcp PORT or --record FILE")
    return sinks


def eprint(*parts) -> None:
    print(*parts, file=sys.stderr, flush=True)
