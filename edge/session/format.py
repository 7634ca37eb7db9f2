"""The recorded-session format: MCAP with Foxglove's schemas.

A session opens in Foxglove Studio: the camera on ``/camera/image``
(``foxglove.CompressedImage``, JPEG), its intrinsics on ``/camera/calibration``
(``foxglove.CameraCalibration``), the true track on ``/truth/fix``
(``foxglove.LocationFix``, heading in radians clockwise from north). The raw sensor
bytes stay raw, on channels of their own with JSON messages (and JSON schemas):

  /gps/nmea        {"data_b64"}: bytes as they arrived from the receiver's serial line
  /gps/fix         foxglove.LocationFix: the receiver's fixes, for the map (imports)
  /compass/raw     {"x", "y", "z", "overflow"}: the chip's raw signed counts, chip axes
  /compass/config  {"chip", "address", "lsb_per_gauss", "rate_hz", "registers", "calibration"}
  /imu/accel       {"x", "y", "z"}: the accelerometer's raw signed counts, chip axes (where one is fitted)
  /imu/config      {"chip", "address", "lsb_per_g", "range_g", "rate_hz", "orientation"}
  /truth/state     {"east_m", "north_m", "up_m", "heading_true_deg", "heading_mag_deg",
                    "speed_mps", "yaw_rate_dps", "area"}: ENU metres around the datum
  /labels/degradation  {"sensor", "kind", "start_s", "end_s", ...}: one per labelled span

Log times are nanoseconds since the Unix epoch (UTC); the session's metadata record
``session`` holds scenario, seed, datum, camera and the start time.
"""

from __future__ import annotations

import json

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from google.protobuf import descriptor_pb2

TOPIC_IMAGE = "/camera/image"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_NMEA = "/gps/nmea"
TOPIC_COMPASS = "/compass/raw"
TOPIC_COMPASS_CONFIG = "/compass/config"
TOPIC_ACCEL = "/imu/accel"
TOPIC_ACCEL_CONFIG = "/imu/config"
TOPIC_TRUTH_FIX = "/truth/fix"
TOPIC_GPS_FIX = "/gps/fix"
TOPIC_TRUTH_STATE = "/truth/state"
TOPIC_LABELS = "/labels/degradation"

# what the loop writes (edge replay --out, edge run output.mcap): the "why" of every fix
TOPIC_FUSED_FIX = "/edge/fix"            # foxglove.LocationFix: the fused fix
TOPIC_GPS_INPUT = "/edge/gps"            # foxglove.LocationFix: the receiver's fixes as the loop read them
TOPIC_VISION_PREFIX = "/edge/vision/"    # + method: foxglove.LocationFix, each vision estimate
TOPIC_DETECTIONS = "/edge/detections"    # foxglove.ImageAnnotations over /camera/image
TOPIC_HEALTH = "/edge/health"            # {"sensor", "old", "new", "reason"}: every transition
TOPIC_STATUS = "/edge/status"            # {"gps", "compass", "mode", "sigma_m", ...}: each output epoch
TOPIC_NMEA_OUT = "/edge/nmea"            # {"data_b64"}: the NMEA the loop published

PROTOBUF_TOPICS = {
    TOPIC_IMAGE: CompressedImage,
    TOPIC_CALIBRATION: CameraCalibration,
    TOPIC_TRUTH_FIX: LocationFix,
    TOPIC_GPS_FIX: LocationFix,
    TOPIC_FUSED_FIX: LocationFix,
    TOPIC_GPS_INPUT: LocationFix,
    TOPIC_DETECTIONS: ImageAnnotations,
}


def protobuf_class(topic: str):
    """The protobuf class of a topic (the vision topics are LocationFix), or None for JSON."""
    if topic.startswith(TOPIC_VISION_PREFIX):
        return LocationFix
    return PROTOBUF_TOPICS.get(topic)
PROTOBUF_CLASSES = {cls.DESCRIPTOR.full_name: cls for cls in (CompressedImage, CameraCalibration, LocationFix,
                                                              ImageAnnotations)}

_NUMBER = {"type": "number"}
JSON_SCHEMAS = {
    TOPIC_NMEA: ("edge.NmeaBytes", {"type": "object", "properties": {"data_b64": {"type": "string"}}}),
    TOPIC_COMPASS: ("edge.CompassCounts", {"type": "object", "properties": {
        "x": {"type": "integer"}, "y": {"type": "integer"}, "z": {"type": "integer"},
        "overflow": {"type": "boolean"}}}),
    TOPIC_COMPASS_CONFIG: ("edge.CompassConfig", {"type": "object"}),
    TOPIC_ACCEL: ("edge.AccelCounts", {"type": "object", "properties": {
        "x": {"type": "integer"}, "y": {"type": "integer"}, "z": {"type": "integer"}}}),
    TOPIC_ACCEL_CONFIG: ("edge.AccelConfig", {"type": "object"}),
    TOPIC_TRUTH_STATE: ("edge.TruthState", {"type": "object", "properties": {
        k: _NUMBER for k in ("east_m", "north_m", "up_m", "heading_true_deg", "heading_mag_deg", "speed_mps",
                             "yaw_rate_dps")}}),
    TOPIC_HEALTH: ("edge.HealthTransition", {"type": "object", "properties": {
        "sensor": {"type": "string"}, "old": {"type": "string"}, "new": {"type": "string"},
        "reason": {"type": "string"}}}),
    TOPIC_STATUS: ("edge.LoopStatus", {"type": "object"}),
    TOPIC_NMEA_OUT: ("edge.NmeaBytes", {"type": "object", "properties": {"data_b64": {"type": "string"}}}),
    TOPIC_LABELS: ("edge.DegradationSpan", {"type": "object", "properties": {
        "sensor": {"type": "string"}, "kind": {"type": "string"}, "start_s": _NUMBER, "end_s": _NUMBER}}),
}


def file_descriptor_set(message_class) -> bytes:
    """The FileDescriptorSet of a protobuf message and everything it imports: the schema
    data MCAP wants for the 'protobuf' encoding."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(file_descriptor):
        if file_descriptor.name in seen:
            return
        for dep in file_descriptor.dependencies:
            add(dep)
        seen.add(file_descriptor.name)
        proto = descriptor_pb2.FileDescriptorProto()
        file_descriptor.CopyToProto(proto)
        fds.file.append(proto)

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


def json_schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema).encode()
