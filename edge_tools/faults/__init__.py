"""Fault suite: seeded fuzzers of every reader that takes outside input (NMEA, compass CSV,
sessions, configuration), each returning a ``FuzzReport``; ``scripts/fault_suite.py`` runs them
all within a time budget and writes the results page."""
