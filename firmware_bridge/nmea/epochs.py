"""Group parsed sentences into receiver epochs and summarise each as a ``GpsFix``.

An epoch is the burst of sentences a receiver sends for one solution. A new epoch
starts when a time-stamped sentence (GGA, RMC, GST, ZDA) carries a time of day other
than the current epoch's, when a GGA or RMC repeats within the epoch, or, for live
streams, when the line has been idle for ``idle_s`` seconds (host monotonic clock).
Sentences without a time (GSA, GSV, VTG, HDT) join the epoch in progress, as do the
GGA and RMC of other talkers (GPGGA and GLGGA of one multi-system epoch); the fix takes
the combined (GN) or best of them.

The date comes from RMC or ZDA; later epochs without either carry the last date
forward, rolling it over when the time of day wraps past midnight.
"""

from __future__ import annotations

import datetime as dt

from .fix import GpsFix
from .sentences import GGA, GSA, GST, GSV, HDT, RMC, VTG, ZDA, Sentence

_TIMED = (GGA, RMC, GST, ZDA)


def _first(sentences, cls):
    for s in sentences:
        if isinstance(s, cls):
            return s
    return None


def _best_gga(sentences) -> GGA | None:
    """Of several GGA in one epoch (GPGGA and GLGGA from a multi-system receiver), the
    combined solution (GN) first, then one with a fix, then the most satellites."""
    ggas = [s for s in sentences if isinstance(s, GGA)]
    return max(ggas, key=lambda g: (g.talker == "GN", g.quality > 0, g.satellites or 0), default=None)


def _best_rmc(sentences) -> RMC | None:
    rmcs = [s for s in sentences if isinstance(s, RMC)]
    return max(rmcs, key=lambda r: (r.talker == "GN", r.status == "A"), default=None)


class EpochAssembler:
    """Feed sentences with ``push``; completed epochs come back as ``GpsFix``."""

    def __init__(self, idle_s: float | None = None):
        self.idle_s = idle_s
        self.epochs = 0
        self._current: list[Sentence] = []
        self._time: dt.time | None = None
        self._date: dt.date | None = None
        self._last_tod: dt.time | None = None

    def push(self, sentence: Sentence) -> list[GpsFix]:
        """Add one sentence; return the epoch it closed, if any."""
        out: list[GpsFix] = []
        if self._current and self._starts_new_epoch(sentence):
            out.append(self._close())
        self._current.append(sentence)
        if isinstance(sentence, _TIMED) and sentence.time is not None and self._time is None:
            self._time = sentence.time
        return out

    def flush(self) -> GpsFix | None:
        """Close the epoch in progress (end of stream, or an idle line)."""
        return self._close() if self._current else None

    def pending_since(self) -> float | None:
        """Arrival time of the newest sentence in the open epoch, if any."""
        return self._current[-1].t_mono if self._current else None

    def _starts_new_epoch(self, s: Sentence) -> bool:
        last = self._current[-1]
        if (
            self.idle_s is not None
            and s.t_mono is not None
            and last.t_mono is not None
            and s.t_mono - last.t_mono > self.idle_s
        ):
            return True
        if isinstance(s, _TIMED) and s.time is not None and self._time is not None:
            if s.time != self._time:
                return True
        if isinstance(s, (GGA, RMC)):  # the same sentence from the same talker again
            return any(type(x) is type(s) and x.talker == s.talker for x in self._current)
        return False

    def _close(self) -> GpsFix:
        sentences, self._current = self._current, []
        self._time = None
        self.epochs += 1
        return self._summarise(sentences)

    def _resolve_date(self, tod: dt.time | None, sentences) -> dt.date | None:
        rmc = _best_rmc(sentences)
        zda = _first(sentences, ZDA)
        date = (rmc.date if rmc else None) or (zda.date if zda else None)
        if date is not None:
            self._date = date
        elif self._date is not None and tod is not None and self._last_tod is not None:
            # No date this epoch: roll the carried date over midnight.
            if _seconds(tod) < _seconds(self._last_tod) - 43200:
                try:
                    self._date += dt.timedelta(days=1)
                except OverflowError:  # a date of 9999-12-31 carried over midnight
                    self._date = None
        if tod is not None:
            self._last_tod = tod
        return self._date

    def _summarise(self, sentences: list[Sentence]) -> GpsFix:
        gga = _best_gga(sentences)
        rmc = _best_rmc(sentences)
        vtg = _first(sentences, VTG)
        gst = _first(sentences, GST)
        hdt = _first(sentences, HDT)
        gsas = [s for s in sentences if isinstance(s, GSA)]
        gsa = gsas[0] if gsas else None

        tod = None
        for s in sentences:
            if isinstance(s, _TIMED) and s.time is not None:
                tod = s.time
                break
        date = self._resolve_date(tod, sentences)
        utc = None
        if date is not None and tod is not None:
            utc = dt.datetime.combine(date, tod, tzinfo=dt.timezone.utc)

        lat = lon = None
        if gga is not None and gga.lat_deg is not None:
            lat, lon = gga.lat_deg, gga.lon_deg
        elif rmc is not None:
            lat, lon = rmc.lat_deg, rmc.lon_deg

        in_view = {}
        for s in sentences:
            if isinstance(s, GSV) and s.satellites_in_view is not None:
                in_view.setdefault((s.talker, s.signal_id), s.satellites_in_view)

        speed = rmc.speed_mps if rmc and rmc.speed_mps is not None else None
        course = rmc.course_deg if rmc and rmc.course_deg is not None else None
        if vtg is not None:
            speed = speed if speed is not None else vtg.speed_mps
            course = course if course is not None else vtg.course_deg

        fix_types = [g.fix_type for g in gsas if g.fix_type is not None]
        kinds = tuple(dict.fromkeys(s.kind for s in sentences))
        return GpsFix(
            utc=utc,
            time_of_day=tod,
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=gga.alt_msl_m if gga else None,
            geoid_sep_m=gga.geoid_sep_m if gga else None,
            quality=gga.quality if gga else None,
            satellites=gga.satellites if gga else None,
            satellites_in_view=sum(in_view.values()) if in_view else None,
            hdop=(gga.hdop if gga and gga.hdop is not None else (gsa.hdop if gsa else None)),
            pdop=gsa.pdop if gsa else None,
            vdop=gsa.vdop if gsa else None,
            fix_type=max(fix_types) if fix_types else None,
            rms_m=gst.rms_m if gst else None,
            semi_major_m=gst.semi_major_m if gst else None,
            semi_minor_m=gst.semi_minor_m if gst else None,
            orientation_deg=gst.orientation_deg if gst else None,
            sigma_lat_m=gst.sigma_lat_m if gst else None,
            sigma_lon_m=gst.sigma_lon_m if gst else None,
            sigma_alt_m=gst.sigma_alt_m if gst else None,
            rmc_status=rmc.status if rmc else None,
            mode=(rmc.mode if rmc and rmc.mode else (vtg.mode if vtg else None)),
            speed_mps=speed,
            course_deg=course,
            heading_deg=hdt.heading_deg if hdt else None,
            mag_var_deg=rmc.mag_var_deg if rmc else None,
            talker=(gga or rmc or sentences[0]).talker,
            sentence_types=kinds,
            t_mono=sentences[0].t_mono,
            t_mono_last=sentences[-1].t_mono,
        )


def _seconds(t: dt.time) -> float:
    return t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6
