"""JSON schemas of the Foxglove message types quadsitl writes, and builders for their messages.

Transcribed from Foxglove's published schema definitions (github.com/foxglove/schemas,
`schemas/jsonschema/*.json`): FrameTransform, PoseInFrame, LocationFix, Log, CompressedImage.
With the JSON message encoding, Foxglove times are `{"sec", "nsec"}` objects and `bytes` fields
are base64 strings.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from typing import Any

_TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VECTOR3: dict[str, Any] = {
    "type": "object",
    "title": "foxglove.Vector3",
    "properties": {
        "x": {"type": "number", "description": "x coordinate length"},
        "y": {"type": "number", "description": "y coordinate length"},
        "z": {"type": "number", "description": "z coordinate length"},
    },
}
_QUATERNION: dict[str, Any] = {
    "type": "object",
    "title": "foxglove.Quaternion",
    "properties": {
        "x": {"type": "number", "description": "x value"},
        "y": {"type": "number", "description": "y value"},
        "z": {"type": "number", "description": "z value"},
        "w": {"type": "number", "description": "w value"},
    },
}


def _with_doc(base: dict[str, Any], description: str) -> dict[str, Any]:
    return {**base, "description": description}


FRAME_TRANSFORM: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _with_doc(_TIME, "Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _with_doc(_VECTOR3, "Translation component of the transform"),
        "rotation": _with_doc(_QUATERNION, "Rotation component of the transform"),
    },
}

POSE_IN_FRAME: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _with_doc(_TIME, "Timestamp of pose"),
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for pose position and orientation",
        },
        "pose": {
            "title": "foxglove.Pose",
            "description": "Pose in 3D space",
            "type": "object",
            "properties": {
                "position": _with_doc(_VECTOR3, "Point denoting position in 3D space"),
                "orientation": _with_doc(
                    _QUATERNION, "Quaternion denoting orientation in 3D space"
                ),
            },
        },
    },
}

LOCATION_FIX: dict[str, Any] = {
    "title": "foxglove.LocationFix",
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _with_doc(_TIME, "Timestamp of the message"),
        "frame_id": {
            "type": "string",
            "description": "Frame for the sensor. Latitude and "
            "longitude readings are at the origin of the frame.",
        },
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 9,
            "maxItems": 9,
            "description": "Position covariance (m^2) defined relative to a tangential plane "
            "through the reported position. The components are East, North, and Up (ENU), in "
            "row-major order.",
        },
        "position_covariance_type": {
            "title": "foxglove.PositionCovarianceType",
            "description": "If `position_covariance` is available, `position_covariance_type` "
            "must be set to indicate the type of covariance.",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "APPROXIMATED", "const": 1},
                {"title": "DIAGONAL_KNOWN", "const": 2},
                {"title": "KNOWN", "const": 3},
            ],
        },
    },
}

LOG: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _with_doc(_TIME, "Timestamp of log message"),
        "level": {
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0},
                {"title": "DEBUG", "const": 1},
                {"title": "INFO", "const": 2},
                {"title": "WARNING", "const": 3},
                {"title": "ERROR", "const": 4},
                {"title": "FATAL", "const": 5},
            ],
        },
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name"},
        "file": {"type": "string", "description": "Filename"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
}

COMPRESSED_IMAGE: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": _with_doc(_TIME, "Timestamp of image"),
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for the image. The "
            "origin of the frame is the optical center of the camera.",
        },
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed image data",
        },
        "format": {"type": "string", "description": "Image format (jpeg, png, webp, avif)"},
    },
}

#: Schema name (as written to MCAP) -> JSON schema.
SCHEMAS: dict[str, dict[str, Any]] = {
    s["title"]: s for s in (FRAME_TRANSFORM, POSE_IN_FRAME, LOCATION_FIX, LOG, COMPRESSED_IMAGE)
}


def schema_bytes(name: str) -> bytes:
    """The JSON schema text for a Foxglove schema name, as stored in the MCAP Schema record."""
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()


def time_ns_to_stamp(log_time_ns: int) -> dict[str, int]:
    """Nanoseconds since the Unix epoch -> Foxglove `{"sec", "nsec"}`."""
    sec, nsec = divmod(int(log_time_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _xyz(v: Sequence[float]) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _xyzw(q_wxyz: Sequence[float]) -> dict[str, float]:
    return {
        "x": float(q_wxyz[1]),
        "y": float(q_wxyz[2]),
        "z": float(q_wxyz[3]),
        "w": float(q_wxyz[0]),
    }


def frame_transform(
    stamp: dict[str, int],
    parent: str,
    child: str,
    translation_m: Sequence[float],
    q_wxyz: Sequence[float],
) -> dict[str, Any]:
    """A foxglove.FrameTransform message (already in ENU/FLU)."""
    return {
        "timestamp": stamp,
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": _xyz(translation_m),
        "rotation": _xyzw(q_wxyz),
    }


def pose_in_frame(
    stamp: dict[str, int], frame_id: str, position_m: Sequence[float], q_wxyz: Sequence[float]
) -> dict[str, Any]:
    """A foxglove.PoseInFrame message (already in ENU/FLU)."""
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "pose": {"position": _xyz(position_m), "orientation": _xyzw(q_wxyz)},
    }


def location_fix(
    stamp: dict[str, int], frame_id: str, lat_deg: float, lon_deg: float, alt_m: float
) -> dict[str, Any]:
    """A foxglove.LocationFix message (covariance unknown: the sim truth is exact)."""
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": float(alt_m),
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }


def mav_severity_to_log_level(severity: int) -> int:
    """MAVLink MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG) -> foxglove.LogLevel (1 DEBUG .. 5 FATAL)."""
    if severity <= 2:
        return 5
    return {3: 4, 4: 3, 5: 2, 6: 2}.get(severity, 1)


def log(stamp: dict[str, int], level: int, message: str, name: str) -> dict[str, Any]:
    """A foxglove.Log message."""
    return {
        "timestamp": stamp,
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


def compressed_image(stamp: dict[str, int], frame_id: str, data: bytes, fmt: str) -> dict[str, Any]:
    """A foxglove.CompressedImage message (data base64, as the JSON encoding requires)."""
    return {
        "timestamp": stamp,
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": fmt,
    }
