"""NMEA 0183: bytes to typed sentences and per-epoch fixes, and fixes back to sentences."""

from .encode import DEFAULT_SENTENCES, SENTENCE_ORDER, encode_epoch, encode_sentence
from .fix import GpsFix
from .framing import NmeaFramer
from .reader import NmeaReader, ReaderStats, read_nmea_file
from .sentences import GGA, GSA, GST, GSV, HDT, RMC, VTG, ZDA, MalformedSentence, Sentence, Unparsed, parse_frame

__all__ = [
    "DEFAULT_SENTENCES", "GGA", "GSA", "GST", "GSV", "HDT", "RMC", "SENTENCE_ORDER", "VTG", "ZDA",
    "GpsFix", "MalformedSentence", "NmeaFramer", "NmeaReader", "ReaderStats", "Sentence", "Unparsed",
    "encode_epoch", "encode_sentence", "parse_frame", "read_nmea_file",
]
