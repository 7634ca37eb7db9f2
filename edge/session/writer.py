"""Write a session (MCAP) as it happens, so that a killed process loses little.

Every write goes straight to the operating system: each MCAP chunk is on its way to disk
the moment it is complete, so after SIGKILL (or power loss of the process, not of the disk) all but
the chunk being filled are on disk. ``SessionReader`` reads such a file without its
summary. Chunks are at most ``chunk_size`` bytes (default 512 KiB, a few seconds of
camera).
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

from mcap.writer import CompressionType, Writer

from . import format as fmt


class _WriteThrough:
    """A file that hands every write to the operating system at once (the mcap Writer
    would wrap a raw file in a BufferedWriter, which a SIGKILL empties)."""

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        os.close(self._fd)


class SessionWriter:
    def __init__(self, path: str | os.PathLike, metadata: dict, chunk_size: int = 512 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _WriteThrough(self.path)
        # CRCs: of each chunk and of the summary (the library's default), and of the whole data
        # section (metadata, chunk headers and indexes included), which SessionReader checks
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                              enable_data_crcs=True)
        self._writer.start(profile="", library="edge")
        self._writer.add_metadata("session", {k: v if isinstance(v, str) else json.dumps(v)
                                              for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        cls = fmt.protobuf_class(topic)
        if cls is not None:
            schema = self._writer.register_schema(cls.DESCRIPTOR.full_name, "protobuf", fmt.file_descriptor_set(cls))
            channel = self._writer.register_channel(topic, "protobuf", schema)
        else:
            name, schema_json = fmt.JSON_SCHEMAS[topic]
            schema = self._writer.register_schema(name, "jsonschema", fmt.json_schema_bytes(schema_json))
            channel = self._writer.register_channel(topic, "json", schema)
        self._channels[topic] = channel
        return channel

    @property
    def closed(self) -> bool:
        return self._closed

    def write(self, topic: str, t_ns: int, message) -> None:
        """Write a protobuf message or a JSON-able dict on ``topic`` at ``t_ns``."""
        if self._closed:
            raise ValueError(f"session {self.path} is closed")
        data = message.SerializeToString() if hasattr(message, "SerializeToString") else json.dumps(message).encode()
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(self._channel(topic), log_time=int(t_ns), data=data, publish_time=int(t_ns),
                                 sequence=seq)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    # -- typed helpers ---------------------------------------------------------------

    def image(self, t_ns: int, jpeg: bytes, frame_id: str = "camera") -> None:
        msg = fmt.CompressedImage(frame_id=frame_id, data=jpeg, format="jpeg")
        msg.timestamp.FromNanoseconds(int(t_ns))
        self.write(fmt.TOPIC_IMAGE, t_ns, msg)

    def camera_calibration(self, t_ns: int, intrinsics: dict, frame_id: str = "camera") -> None:
        fx, fy, cx, cy = (intrinsics[k] for k in ("fx", "fy", "cx", "cy"))
        msg = fmt.CameraCalibration(frame_id=frame_id, width=int(intrinsics["width"]),
                                    height=int(intrinsics["height"]), distortion_model="plumb_bob",
                                    D=list(intrinsics.get("distortion", [0.0] * 5)),
                                    K=[fx, 0, cx, 0, fy, cy, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                                    P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0])
        msg.timestamp.FromNanoseconds(int(t_ns))
        self.write(fmt.TOPIC_CALIBRATION, t_ns, msg)

    def nmea(self, t_ns: int, data: bytes, topic: str = fmt.TOPIC_NMEA) -> None:
        self.write(topic, t_ns, {"data_b64": base64.b64encode(data).decode()})

    def compass(self, t_ns: int, counts, overflow: bool = False) -> None:
        x, y, z = (int(c) for c in counts)
        self.write(fmt.TOPIC_COMPASS, t_ns, {"x": x, "y": y, "z": z, "overflow": bool(overflow)})

    def accel(self, t_ns: int, counts) -> None:
        x, y, z = (int(c) for c in counts)
        self.write(fmt.TOPIC_ACCEL, t_ns, {"x": x, "y": y, "z": z})

    def location(self, t_ns: int, lat: float, lon: float, alt: float, heading_true_deg: float | None = None,
                 sigma_m: float | None = None, topic: str = fmt.TOPIC_TRUTH_FIX, frame_id: str = "robot",
                 cov_en=None) -> None:
        """A LocationFix; ``sigma_m`` (per axis) gives a diagonal covariance, ``cov_en`` (2x2
        east-north, m^2) a full one (Foxglove's order: east, north, up)."""
        import math

        msg = fmt.LocationFix(frame_id=frame_id, latitude=lat, longitude=lon, altitude=alt)
        if heading_true_deg is not None:
            msg.heading = math.radians(heading_true_deg)
        if cov_en is not None:
            (ee, en), (_, nn) = cov_en
            up = 2.0 * (ee + nn)
            msg.position_covariance.extend([float(ee), float(en), 0, float(en), float(nn), 0, 0, 0, float(up)])
            msg.position_covariance_type = fmt.LocationFix.PositionCovarianceType.KNOWN
        elif sigma_m is not None:
            var = sigma_m * sigma_m
            msg.position_covariance.extend([var, 0, 0, 0, var, 0, 0, 0, 4 * var])
            msg.position_covariance_type = fmt.LocationFix.PositionCovarianceType.DIAGONAL_KNOWN
        msg.timestamp.FromNanoseconds(int(t_ns))
        self.write(topic, t_ns, msg)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
