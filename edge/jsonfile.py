"""JSON files for the project's calibration and map objects."""

from __future__ import annotations

import json
import os


def write_json(path: str | os.PathLike, obj, indent: int | None = 2) -> None:
    """Write ``obj`` as JSON, creating the folder; a trailing newline, like an editor."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as handle:
        json.dump(obj, handle, indent=indent)
        handle.write("\n")


class JsonFile:
    """``save``/``load`` for classes that have ``to_json`` and ``from_json``."""

    def save(self, path: str | os.PathLike) -> None:
        write_json(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike):
        with open(path) as handle:
            return cls.from_json(json.load(handle))
