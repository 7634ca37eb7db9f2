"""What a session's verified layout says about it: intact, truncated or damaged, and what was lost.

- ``intact``: every chunk passed its CRC, the data section its CRC (where written), the summary
  its CRC, and the messages read are the messages the statistics count;
- ``truncated``: a recording cut short (SIGKILL, power loss): no footer, nothing damaged before
  the cut; the chunk being written when it stopped is lost;
- ``damaged``: anything else. Every message returned is still from a chunk that passed its CRC;
  ``messages_lost`` and ``lost`` (per topic, with the time spans) say what is missing, from the
  summary's statistics and chunk index where they survive, else from the message index records
  next to the damaged chunks (then a lower bound: ``lost_exact`` False).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .scan import Layout

MAX_PROBLEMS = 12


@dataclass
class SessionIntegrity:
    state: str                       # intact, truncated, damaged
    messages: int                    # messages read (every one from a verified chunk)
    messages_expected: int | None    # the statistics' count, where they survive
    messages_lost: int               # exact where lost_exact, else a lower bound
    lost_exact: bool
    chunks: int                      # chunks read
    chunks_lost: int                 # chunks damaged or missing
    lost: dict[str, dict] = field(default_factory=dict)   # topic -> {messages, spans: [[t0_ns, t1_ns]]}
    problems: list[str] = field(default_factory=list)     # one line each: where and why
    unverified_chunks: int = 0       # chunks (or records outside chunks) without CRC, accepted unchecked
    t0_ns: int | None = None         # the earliest time known, for the spans in seconds
    data_crc: str = "ok"             # ok, absent (a file written without it), mismatch, missing

    @property
    def intact(self) -> bool:
        return self.state == "intact"

    def headline(self) -> str:
        """The state and the counts, without the details."""
        if self.state == "intact":
            checked = "every CRC verified" if not self.unverified_chunks else \
                f"{self.unverified_chunks} chunks or runs of records without CRC (unverified)"
            if self.data_crc == "absent":
                checked += " (the file has no data-section CRC: its metadata is unverified)"
            return f"intact: {self.messages} messages in {self.chunks} chunks, {checked}"
        if self.state == "truncated":
            return f"truncated (a recording cut short): {self.messages} messages read, the chunk being written is lost"
        if self.messages_expected is not None:
            return f"damaged: recovered {self.messages} of {self.messages_expected} messages ({self.messages_lost} lost" \
                   + (f", {self.chunks_lost} chunks)" if self.chunks_lost else ")")
        return f"damaged: recovered {self.messages} messages, {'' if self.lost_exact else 'at least '}" \
               f"{self.messages_lost} lost" + (f" in {self.chunks_lost} chunks" if self.chunks_lost else "")

    def summary(self) -> str:
        """One line: the headline, what was lost per topic, and the first problem."""
        line = self.headline()
        spans = [f"{topic} {e['messages'] if e['messages'] is not None else '?'} ({self.spans_text(e)})"
                 for topic, e in sorted(self.lost.items())]
        if spans:
            line += "; lost " + ", ".join(spans)
        if self.problems:
            line += "; " + self.problems[0] + (f" (+{len(self.problems) - 1} more)" if len(self.problems) > 1 else "")
        return line

    def spans_text(self, e: dict) -> str:
        """A lost entry's spans in seconds from the earliest time known: '2.4-4.9, 7.4-9.8 s'."""
        if not e["spans"]:
            return "time unknown"
        t0 = self.t0_ns or 0
        return ", ".join(f"{(a - t0) / 1e9:.1f}-{(b - t0) / 1e9:.1f}" for a, b in e["spans"]) + " s"

    def to_json(self) -> dict:
        t0 = self.t0_ns or 0
        return {"state": self.state, "summary": self.summary(), "messages": self.messages,
                "messages_expected": self.messages_expected, "messages_lost": self.messages_lost,
                "lost_exact": self.lost_exact, "chunks": self.chunks, "chunks_lost": self.chunks_lost,
                "unverified_chunks": self.unverified_chunks, "data_crc": self.data_crc,
                "lost": {k: {"messages": v["messages"], "spans_ns": v["spans"],
                             "spans_s": [[round((a - t0) / 1e9, 3), round((b - t0) / 1e9, 3)] for a, b in v["spans"]]}
                         for k, v in sorted(self.lost.items())},
                "problems": list(self.problems)}


def assess(lay: Layout) -> SessionIntegrity:
    """The integrity of a scanned file (see the module's docstring)."""
    good = lay.good
    recovered: dict[int, int] = {}
    for ch in good:
        for cid, (n, _, _) in ch.channels.items():
            recovered[cid] = recovered.get(cid, 0) + n
    orphans = sum(n for cid, n in recovered.items() if cid not in lay.channels)
    recovered = {cid: n for cid, n in recovered.items() if cid in lay.channels}
    problems = _problems(lay, orphans)
    topic = {cid: c.topic for cid, c in lay.channels.items()}
    chunks_lost = sum(1 for ch in lay.chunks if ch.error is not None)
    raw: dict[int | None, list] = {}          # channel id (None: unknown) -> lost [t0, t1] spans
    counts: dict[int | None, int | None] = {}
    stats = lay.statistics
    if stats is not None:
        per = {cid: n - recovered.get(cid, 0) for cid, n in stats.channel_message_counts.items()}
        messages_lost, exact = sum(max(0, n) for n in per.values()), True
        missing = _missing_chunks(lay)
        chunks_lost = max(chunks_lost, len(missing))
        for entry in missing:
            for cid in entry.message_index_offsets:
                raw.setdefault(cid, []).append([entry.message_start_time, entry.message_end_time])
        counts = {cid: n for cid, n in per.items() if n > 0}
        if any(n < 0 for n in per.values()) or recovered.keys() - per.keys():
            problems.append("more messages read than the statistics count")
        if stats.message_count != sum(stats.channel_message_counts.values()):
            problems.append("the statistics disagree with themselves")
    else:
        messages_lost, exact = orphans, lay.data_crc == "ok"    # else chunks may be gone whole
        for ch in lay.chunks:
            if ch.error is not None and not ch.indexed:
                exact = False
                raw.setdefault(None, []).append(list(ch.header_span))
                counts[None] = None
            for cid, (n, t0, t1) in ch.indexed.items() if ch.error is not None else ():
                messages_lost += n
                raw.setdefault(cid, []).append([t0, t1])
                counts[cid] = (counts.get(cid) or 0) + n
    lost = {}
    for cid, n in counts.items():
        name = "(unknown topics)" if cid is None else topic.get(cid, f"channel {cid}")
        kept = [(c.channels[cid][1], c.channels[cid][2]) for c in good if cid in c.channels]
        lost[name] = {"messages": n, "spans": _merge(raw.get(cid, []), kept)}
    known = [ch.first_ns for ch in good if ch.channels] + [sp[0] for e in lost.values() for sp in e["spans"]]
    damaged = bool(problems) or messages_lost > 0 or chunks_lost > 0
    state = "damaged" if damaged else "truncated" if not lay.footer else "intact"
    if state == "truncated":
        exact = False
        problems.append(_cut_line(lay))
    return SessionIntegrity(state, sum(recovered.values()),
                            stats.message_count if stats is not None else None, messages_lost, exact,
                            sum(1 for ch in good if ch.compression is not None), chunks_lost, lost, problems,
                            sum(1 for ch in good if not ch.crc if ch.compression is not None or lay.data_crc != "ok"),
                            min(known) if known else None, lay.data_crc)


def _cut_line(lay: Layout) -> str:
    if lay.cut_at is not None:
        return f"cut short at byte {lay.cut_at} of {lay.size} (no summary)"
    if lay.data_end is not None:
        return "cut short after its data section (no footer): every message is there"
    return f"cut short after byte {lay.size} (no summary)"


def _problems(lay: Layout, orphans: int) -> list[str]:
    """One line per thing found wrong (chunks first), at most MAX_PROBLEMS."""
    out = [f"chunk at byte {ch.offset}: {ch.error}" for ch in lay.chunks if ch.error is not None]
    out += [f"bytes {a}-{b} unreadable, skipped" for a, b in lay.skipped]
    if not lay.head_magic:
        out.append("the leading MCAP magic is damaged")
    if lay.summary == "damaged":
        out.append("the summary fails its CRC: read without it")
    elif lay.summary == "shifted":
        out.append(f"the summary is {abs(lay.summary_shift)} bytes {'before' if lay.summary_shift > 0 else 'after'} "
                   f"where the footer says: bytes were {'deleted' if lay.summary_shift > 0 else 'inserted'}")
    if lay.data_crc == "mismatch":
        out.append("the data section fails its CRC: damage outside the messages (chunk headers, indexes "
                   "or metadata)")
    if lay.footer and lay.data_end is None and not lay.skipped:
        out.append("no DataEnd record")
    if orphans:
        out.append(f"{orphans} messages on channels whose definition was lost")
    if len(out) > MAX_PROBLEMS:
        out = out[:MAX_PROBLEMS - 1] + [f"... and {len(out) - MAX_PROBLEMS + 1} more"]
    return out


def _missing_chunks(lay: Layout) -> list:
    """The chunk index entries no verified chunk answers (by offset, else by span and size)."""
    offsets = {ch.offset for ch in lay.good} if lay.summary == "ok" else set()
    spans = {(ch.header_span, ch.uncompressed_size) for ch in lay.good}
    return [e for e in lay.chunk_indexes if e.chunk_start_offset not in offsets
            and ((e.message_start_time, e.message_end_time), e.uncompressed_size) not in spans]


def _merge(spans: list, kept: list) -> list:
    """Lost [t0, t1] spans of one channel, sorted, neighbours joined where no message of the
    channel was kept between them."""
    out: list = []
    for t0, t1 in sorted(spans):
        if out and not any(out[-1][1] < k1 and k0 < t0 for k0, k1 in kept):
            out[-1][1] = max(out[-1][1], t1)
        else:
            out.append([t0, t1])
    return out
