"""NMEA input: bytes in, typed sentences and one ``GpsFix`` per epoch out."""

from __future__ import annotations

import os
from collections import Counter, deque
from dataclasses import dataclass, field

from .epochs import EpochAssembler
from .fix import GpsFix
from .framing import DEFAULT_MAX_LENGTH, FramerStats, NmeaFramer
from .sentences import GGA, MalformedSentence, Sentence, parse_frame

MALFORMED = "malformed"


@dataclass
class ReaderStats:
    """Counts over everything fed to a reader.

    ``sentences`` counts every candidate sentence (valid or not); ``valid`` those that
    passed checksum, header and field checks; ``rejected`` the rest by reason;
    ``fixes`` valid GGA with quality above 0; ``epochs`` completed epochs.
    ``malformed_by_type`` counts, by type, sentences whose checksum was right but
    whose fields could not be read (a time of '|19322|', a date of '2208-1') or lie
    outside their plausible range (quality 99, a speed of 400 digits; the rules are in
    ``firmware_bridge.nmea.sentences``); ``malformed_by_reason`` names each refusal as
    ``TYPE.field:reason`` (``GGA.quality:out_of_range``, ``GGA.position:half_position``,
    ``RMC.date:syntax``). All of them are ``rejected['malformed']``.
    """

    framer: FramerStats = field(default_factory=FramerStats)
    valid: int = 0
    by_type: Counter = field(default_factory=Counter)
    malformed_by_type: Counter = field(default_factory=Counter)
    malformed_by_reason: Counter = field(default_factory=Counter)
    fixes: int = 0
    epochs: int = 0
    recent_errors: deque = field(default_factory=lambda: deque(maxlen=10))

    @property
    def sentences(self) -> int:
        return self.framer.sentences

    @property
    def rejected(self) -> Counter:
        out = Counter(self.framer.rejected)
        malformed = sum(self.malformed_by_type.values())
        if malformed:
            out[MALFORMED] = malformed
        return out

    def to_json(self) -> dict:
        rejected = self.rejected
        return {
            "sentences": self.sentences,
            "valid": self.valid,
            "bad_checksum": rejected.get("bad_checksum", 0),
            "by_type": dict(sorted(self.by_type.items())),
            "fixes": self.fixes,
            "epochs": self.epochs,
            "rejected": dict(sorted(rejected.items())),
            "malformed_by_type": dict(sorted(self.malformed_by_type.items())),
            "malformed_by_reason": dict(sorted(self.malformed_by_reason.items())),
            "noise_bytes": self.framer.noise_bytes,
            "binary_frames": dict(sorted(self.framer.binary_frames.items())),
            "binary_abandoned": dict(sorted(self.framer.binary_abandoned.items())),
        }


class NmeaReader:
    """Incremental NMEA reader over any byte stream.

    ``feed`` returns the valid sentences completed by a chunk; fixes for completed
    epochs accumulate and are collected with ``take_fixes``. See ``EpochAssembler``
    for ``idle_s`` and ``NmeaFramer`` for ``max_length`` and ``require_checksum``.
    """

    def __init__(
        self,
        max_length: int = DEFAULT_MAX_LENGTH,
        require_checksum: bool = True,
        idle_s: float | None = None,
    ):
        self.stats = ReaderStats()
        self._framer = NmeaFramer(max_length, require_checksum)
        self.stats.framer = self._framer.stats
        self._epochs = EpochAssembler(idle_s)
        self._fixes: deque[GpsFix] = deque()

    def feed(self, data: bytes, t_mono: float | None = None) -> list[Sentence]:
        return self._accept(self._framer.feed(data, t_mono))

    def flush(self, t_mono: float | None = None) -> list[Sentence]:
        """End of stream: finish the last sentence and the last epoch."""
        out = self._accept(self._framer.flush(t_mono))
        self.close_epoch()
        return out

    def close_epoch(self) -> None:
        """Close the epoch in progress now (a live line gone quiet)."""
        fix = self._epochs.flush()
        if fix is not None:
            self._add_fix(fix)

    def epoch_open_since(self) -> float | None:
        """Arrival time of the newest sentence of the still-open epoch."""
        return self._epochs.pending_since()

    def take_fixes(self) -> list[GpsFix]:
        out = list(self._fixes)
        self._fixes.clear()
        return out

    def _add_fix(self, fix: GpsFix) -> None:
        self.stats.epochs += 1
        self._fixes.append(fix)

    def _accept(self, frames) -> list[Sentence]:
        out = []
        for frame in frames:
            try:
                sentence = parse_frame(frame)
            except Exception as exc:  # a reader must never die on its input
                if isinstance(exc, MalformedSentence):
                    reason = f"{frame.kind}.{exc.field or 'sentence'}:{exc.reason}"
                else:  # a parser bug, not the input's fault: still counted, never fatal
                    reason = f"{frame.kind}.sentence:{type(exc).__name__}"
                self.stats.malformed_by_type[frame.kind] += 1
                self.stats.malformed_by_reason[reason] += 1
                self.stats.recent_errors.append(f"{frame.raw[:40]!r}: {exc}")
                continue
            self.stats.valid += 1
            self.stats.by_type[sentence.kind] += 1
            if isinstance(sentence, GGA) and sentence.quality > 0:
                self.stats.fixes += 1
            for fix in self._epochs.push(sentence):
                self._add_fix(fix)
            out.append(sentence)
        return out


@dataclass
class NmeaLog:
    """A whole recording read at once."""

    path: str
    sentences: list[Sentence]
    fixes: list[GpsFix]
    stats: ReaderStats


def read_nmea_file(path: str | os.PathLike, chunk_size: int = 65536, **reader_options) -> NmeaLog:
    """Read an NMEA recording (any bytes) from a file."""
    reader = NmeaReader(**reader_options)
    sentences: list[Sentence] = []
    fixes: list[GpsFix] = []
    with open(path, "rb") as handle:
        while chunk := handle.read(chunk_size):
            sentences += reader.feed(chunk)
            fixes += reader.take_fixes()
    sentences += reader.flush()
    fixes += reader.take_fixes()
    return NmeaLog(os.fspath(path), sentences, fixes, reader.stats)
