"""The log contract as constants: channel topics, schema names and their JSON Schemas.

Every run log (``run-NNN.mcap``) carries the channels listed in ``CHANNELS``, JSON
encoded, each with its JSON Schema stored in the file (schema encoding
``jsonschema``). The writer registers channels from here and nowhere else, the tests
validate samples against these schemas, and tools outside grc may import this module
to learn the contract. Units: metres, radians, mm^2; times: nanoseconds (log time) or
seconds (``t``, backend clock since ``reset``).

The ``/grc/*`` schemas name the contract's required keys; every object admits extra
fields ("add fields freely, rename none"). The Foxglove schemas (``foxglove.*``) are
written from Foxglove's published definitions (github.com/foxglove/schemas,
``schemas/jsonschema``) so Foxglove recognises them by name and draws them; like the
published ones they list properties and do not mark them required.

The ``/grc/*`` schemas of meta, plan, step, summary and replan are derived from the
dataclasses of ``grc.logs.records``. One concept (the contract) in one file, hence its
length: most of it is Foxglove's published schemas, transcribed.

Pure data: no I/O, no mcap, no numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from grc.logs.records import STATUS_ABORTED, STATUS_COMPLETE, Meta, Plan, Replan, Step, Summary, record_schema

JSON = "json"  # MCAP message encoding
JSONSCHEMA = "jsonschema"  # MCAP schema encoding
DRAFT = "https://json-schema.org/draft/2020-12/schema"

# ---------------------------------------------------------------- topics
META = "/grc/meta"
PLAN = "/grc/plan"
STEP = "/grc/step"
SUMMARY = "/grc/summary"
REPLAN = "/grc/replan"
TRUTH = "/grc/truth"
CAMERA = "/grc/camera"
SCENE = "/grc/scene"
POSE_PLANNED = "/grc/pose/planned"
POSE_COMMANDED = "/grc/pose/commanded"
POSE_REACHED = "/grc/pose/reached"
GRID = "/grc/grid"
TRANSFORM = "/grc/tf"
CAMERA_CALIBRATION = "/grc/camera/calibration"

#: The contract's own channels (everything the report reads), in write order.
GRC_TOPICS = (META, PLAN, STEP, TRUTH, REPLAN, SUMMARY)
POSE_TOPICS = (POSE_PLANNED, POSE_COMMANDED, POSE_REACHED)


# Foxglove enum values used by the writer.
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
FLOAT32 = 7  # foxglove.NumericType


# ---------------------------------------------------------------- building blocks
def _num(description: str = "") -> dict[str, Any]:
    return {"type": "number", "description": description} if description else {"type": "number"}


def _time(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _duration(description: str) -> dict[str, Any]:
    return {
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _xyz(title: str, description: str, what: str) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {axis: _num(f"{axis} coordinate {what}") for axis in "xyz"},
    }


def _vector3(description: str = "Point denoting position in 3D space") -> dict[str, Any]:
    return _xyz("foxglove.Vector3", description, "length")


def _point3() -> dict[str, Any]:
    return _xyz("foxglove.Point3", "A point representing a position in 3D space", "position")


def _quaternion() -> dict[str, Any]:
    return {
        "title": "foxglove.Quaternion",
        "description": "Quaternion denoting orientation in 3D space",
        "type": "object",
        "properties": {k: _num(f"{k} value") for k in "xyzw"},
    }


def _pose(description: str) -> dict[str, Any]:
    return {
        "title": "foxglove.Pose",
        "description": description,
        "type": "object",
        "properties": {"position": _vector3(), "orientation": _quaternion()},
    }


def _color(description: str) -> dict[str, Any]:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return {
        "title": "foxglove.Color",
        "description": description,
        "type": "object",
        "properties": {k: _num(f"{v} value between 0 and 1") for k, v in names.items()},
    }


def _indices() -> dict[str, Any]:
    return {
        "type": "array",
        "items": {"type": "integer", "minimum": 0},
        "description": "Indices into the `points` and `colors` attribute arrays",
    }


def _base64(description: str) -> dict[str, Any]:
    return {"type": "string", "contentEncoding": "base64", "description": description}


def _enum(title: str, description: str, values: dict[str, int]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": name, "const": value} for name, value in values.items()],
    }


def _array(items: dict[str, Any], description: str) -> dict[str, Any]:
    return {"type": "array", "items": items, "description": description}


# ---------------------------------------------------------------- foxglove schemas
COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of image"),
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for the image. The origin of the frame is the "
            "optical center of the camera. +x points to the right in the image, +y points "
            "down, and +z points into the plane of the image.",
        },
        "data": _base64("Compressed image data"),
        "format": {
            "type": "string",
            "description": "Image format. Supported values: image media types supported by "
            "Chrome, such as `webp`, `jpeg`, `png`",
        },
    },
}

POSE_IN_FRAME_SCHEMA: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of pose"),
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for pose position and orientation",
        },
        "pose": _pose("Pose in 3D space"),
    },
}

FRAME_TRANSFORM_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector3("Translation component of the transform"),
        "rotation": _quaternion(),
    },
}

_MATRIX = {"type": "array", "items": {"type": "number"}}

CAMERA_CALIBRATION_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CameraCalibration",
    "description": "Camera calibration parameters",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of calibration data"),
        "frame_id": {
            "type": "string",
            "description": "Frame of reference for the camera. The origin of the frame is the optical "
            "center of the camera. +x points to the right in the image, +y points down, and +z points "
            "into the plane of the image.",
        },
        "width": {"type": "integer", "minimum": 0, "description": "Image width"},
        "height": {"type": "integer", "minimum": 0, "description": "Image height"},
        "distortion_model": {
            "type": "string",
            "description": "Name of distortion model. Supported parameters: `plumb_bob` (k1, k2, p1, p2, k3) "
            "and `rational_polynomial` (k1, k2, p1, p2, k3, k4, k5, k6).",
        },
        "D": {**_MATRIX, "description": "Distortion parameters"},
        "K": {**_MATRIX, "minItems": 9, "maxItems": 9,
              "description": "Intrinsic camera matrix (3x3 row-major matrix)"},
        "R": {**_MATRIX, "minItems": 9, "maxItems": 9,
              "description": "Rectification matrix (stereo cameras only, 3x3 row-major matrix)"},
        "P": {**_MATRIX, "minItems": 12, "maxItems": 12,
              "description": "Projection/camera matrix (3x4 row-major matrix)"},
    },
}

_PACKED_ELEMENT_FIELD: dict[str, Any] = {
    "title": "foxglove.PackedElementField",
    "description": "A field present within each element in a byte array of packed elements.",
    "type": "object",
    "properties": {
        "name": {"type": "string", "description": "Name of the field"},
        "offset": {
            "type": "integer",
            "minimum": 0,
            "description": "Byte offset from start of data buffer",
        },
        "type": _enum(
            "foxglove.NumericType",
            "Type of data in the field. Integers are stored using little-endian byte order.",
            {
                "UNKNOWN": 0,
                "UINT8": 1,
                "INT8": 2,
                "UINT16": 3,
                "INT16": 4,
                "UINT32": 5,
                "INT32": 6,
                "FLOAT32": 7,
                "FLOAT64": 8,
            },
        ),
    },
}

GRID_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Grid",
    "description": "A 2D grid of data",
    "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of grid"),
        "frame_id": {"type": "string", "description": "Frame of reference"},
        "pose": _pose(
            "Origin of grid's corner relative to frame of reference; grid is positioned in "
            "the x-y plane relative to this origin"
        ),
        "column_count": {"type": "integer", "minimum": 0, "description": "Number of grid columns"},
        "cell_size": {
            "title": "foxglove.Vector2",
            "description": "Size of single grid cell along x and y axes, relative to `pose`",
            "type": "object",
            "properties": {"x": _num("x coordinate length"), "y": _num("y coordinate length")},
        },
        "row_stride": {
            "type": "integer",
            "minimum": 0,
            "description": "Number of bytes between rows in `data`",
        },
        "cell_stride": {
            "type": "integer",
            "minimum": 0,
            "description": "Number of bytes between cells within a row in `data`",
        },
        "fields": _array(_PACKED_ELEMENT_FIELD, "Fields in `data`"),
        "data": _base64(
            "Grid cell data, interpreted using `fields`, in row-major (y-major) order"
        ),
    },
}

_ENTITY_PRIMITIVES: dict[str, dict[str, Any]] = {
    "arrows": {
        "title": "foxglove.ArrowPrimitive",
        "description": "A primitive representing an arrow",
        "type": "object",
        "properties": {
            "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
            "shaft_length": _num("Length of the arrow shaft"),
            "shaft_diameter": _num("Diameter of the arrow shaft"),
            "head_length": _num("Length of the arrow head"),
            "head_diameter": _num("Diameter of the arrow head"),
            "color": _color("Color of the arrow"),
        },
    },
    "cubes": {
        "title": "foxglove.CubePrimitive",
        "description": "A primitive representing a cube or rectangular prism",
        "type": "object",
        "properties": {
            "pose": _pose("Position of the center of the cube and orientation of the cube"),
            "size": _vector3("Size of the cube along each axis"),
            "color": _color("Color of the cube"),
        },
    },
    "spheres": {
        "title": "foxglove.SpherePrimitive",
        "description": "A primitive representing a sphere or ellipsoid",
        "type": "object",
        "properties": {
            "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
            "size": _vector3("Size (diameter) of the sphere along each axis"),
            "color": _color("Color of the sphere"),
        },
    },
    "cylinders": {
        "title": "foxglove.CylinderPrimitive",
        "description": "A primitive representing a cylinder, elliptic cylinder, or truncated cone",
        "type": "object",
        "properties": {
            "pose": _pose("Position of the center of the cylinder and orientation of the cylinder"),
            "size": _vector3("Size of the cylinder's bounding box"),
            "bottom_scale": _num("0-1, ratio of the diameter of the cylinder's bottom face"),
            "top_scale": _num("0-1, ratio of the diameter of the cylinder's top face"),
            "color": _color("Color of the cylinder"),
        },
    },
    "lines": {
        "title": "foxglove.LinePrimitive",
        "description": "A primitive representing a series of points connected by lines",
        "type": "object",
        "properties": {
            "type": _enum(
                "foxglove.LineType",
                "Drawing primitive to use for lines",
                {"LINE_STRIP": LINE_STRIP, "LINE_LOOP": LINE_LOOP, "LINE_LIST": LINE_LIST},
            ),
            "pose": _pose("Origin of lines relative to reference frame"),
            "thickness": _num("Line thickness"),
            "scale_invariant": {
                "type": "boolean",
                "description": "Whether `thickness` is in screen pixels (true) or world units",
            },
            "points": _array(_point3(), "Points along the line"),
            "color": _color("Solid color to use for the whole line"),
            "colors": _array(_color("A color in RGBA format"), "Per-point colors"),
            "indices": _indices(),
        },
    },
    "triangles": {
        "title": "foxglove.TriangleListPrimitive",
        "description": "A primitive representing a set of triangles or a surface tiled by triangles",
        "type": "object",
        "properties": {
            "pose": _pose("Origin of triangles relative to reference frame"),
            "points": _array(
                _point3(),
                "Vertices to use for triangles, interpreted as a list of triples (0-1-2, 3-4-5, ...)",
            ),
            "color": _color("Solid color to use for the whole shape"),
            "colors": _array(_color("A color in RGBA format"), "Per-vertex colors"),
            "indices": _indices(),
        },
    },
    "texts": {
        "title": "foxglove.TextPrimitive",
        "description": "A primitive representing a text label",
        "type": "object",
        "properties": {
            "pose": _pose("Position of the center of the text box and orientation of the text"),
            "billboard": {"type": "boolean", "description": "Whether the text always faces the camera"},
            "font_size": _num("Font size (height of one line of text)"),
            "scale_invariant": {
                "type": "boolean",
                "description": "Whether `font_size` is in screen pixels (true) or world units",
            },
            "color": _color("Color of the text"),
            "text": {"type": "string", "description": "Text"},
        },
    },
    "models": {
        "title": "foxglove.ModelPrimitive",
        "description": "A primitive representing a 3D model file loaded from an external URL "
        "or embedded data",
        "type": "object",
        "properties": {
            "pose": _pose("Origin of model relative to reference frame"),
            "scale": _vector3("Scale factor to apply to the model along each axis"),
            "color": _color("Solid color to use for the whole model if `override_color` is true."),
            "override_color": {"type": "boolean", "description": "Whether to use `color`"},
            "url": {"type": "string", "description": "URL pointing to model file"},
            "media_type": {"type": "string", "description": "Media type of embedded model"},
            "data": _base64("Embedded model"),
        },
    },
}

SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": _array(
            {
                "title": "foxglove.SceneEntityDeletion",
                "description": "Command to remove previously published entities",
                "type": "object",
                "properties": {
                    "timestamp": _time(
                        "Timestamp of the deletion. Only matching entities earlier than this "
                        "timestamp will be deleted."
                    ),
                    "type": _enum(
                        "foxglove.SceneEntityDeletionType",
                        "Type of deletion action to perform",
                        {"MATCHING_ID": 0, "ALL": 1},
                    ),
                    "id": {
                        "type": "string",
                        "description": "Identifier which must match if `type` is `MATCHING_ID`.",
                    },
                },
            },
            "Scene entities to delete",
        ),
        "entities": _array(
            {
                "title": "foxglove.SceneEntity",
                "description": "A visual element in a 3D scene. An entity may be composed of "
                "multiple primitives which all share the same frame of reference.",
                "type": "object",
                "properties": {
                    "timestamp": _time("Timestamp of the entity"),
                    "frame_id": {"type": "string", "description": "Frame of reference"},
                    "id": {
                        "type": "string",
                        "description": "Identifier for the entity. A entity will replace any "
                        "prior entity on the same topic with the same `id`.",
                    },
                    "lifetime": _duration(
                        "Length of time (relative to `timestamp`) after which the entity should "
                        "be automatically removed. Zero value indicates the entity should remain "
                        "visible until it is replaced or deleted."
                    ),
                    "frame_locked": {
                        "type": "boolean",
                        "description": "Whether the entity should keep its location in the fixed "
                        "frame (false) or follow the frame specified in `frame_id` (true)",
                    },
                    "metadata": _array(
                        {
                            "title": "foxglove.KeyValuePair",
                            "description": "A key with its associated value",
                            "type": "object",
                            "properties": {
                                "key": {"type": "string", "description": "Key"},
                                "value": {"type": "string", "description": "Value"},
                            },
                        },
                        "Additional user-provided metadata associated with the entity. Keys "
                        "must be unique.",
                    ),
                    **{
                        key: _array(item, f"{key.capitalize()[:-1]} primitives")
                        for key, item in _ENTITY_PRIMITIVES.items()
                    },
                },
            },
            "Scene entities to add or replace",
        ),
    },
}


# ---------------------------------------------------------------- grc schemas
def _grc(title: str, description: str, required: list[str], properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "$schema": DRAFT,
        "title": title,
        "description": description,
        "type": "object",
        "required": required,
        "properties": properties,
        "additionalProperties": True,
    }


# The contract's own messages: schemas derived from the record dataclasses (one source).
META_SCHEMA = record_schema(Meta)
PLAN_SCHEMA = record_schema(Plan)
STEP_SCHEMA = record_schema(Step)
SUMMARY_SCHEMA = record_schema(Summary)
REPLAN_SCHEMA = record_schema(Replan)

TRUTH_SCHEMA = _grc(
    "grc.Truth",
    "Sim-only validation figures per step (never seen by the controller).",
    ["n"],
    {
        "n": {"type": "integer", "minimum": 0},
        "penetration_mm2": _num("Overlap of robot and undeformed real foam, mm^2"),
    },
)


# ---------------------------------------------------------------- the channel table
@dataclass(frozen=True)
class ChannelSpec:
    """One channel of the log contract.

    ``topic``: MCAP channel topic. ``schema_name``: the MCAP schema name (Foxglove's
    exact names for its well-known schemas). ``schema``: the JSON Schema (a dict).
    ``description``: one line for humans. ``once``: at most one message per file.
    """

    topic: str
    schema_name: str
    schema: dict[str, Any]
    description: str
    once: bool = False


CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec(META, "grc.Meta", META_SCHEMA, "what was run", once=True),
    ChannelSpec(PLAN, "grc.Plan", PLAN_SCHEMA, "the planned path", once=True),
    ChannelSpec(STEP, "grc.Step", STEP_SCHEMA, "one per executed state"),
    ChannelSpec(TRUTH, "grc.Truth", TRUTH_SCHEMA, "sim-only validation figures"),
    ChannelSpec(SUMMARY, "grc.Summary", SUMMARY_SCHEMA, "how it ended", once=True),
    ChannelSpec(CAMERA, "foxglove.CompressedImage", COMPRESSED_IMAGE_SCHEMA, "camera frames"),
    ChannelSpec(SCENE, "foxglove.SceneUpdate", SCENE_UPDATE_SCHEMA, "foam outlines and robot"),
    ChannelSpec(POSE_PLANNED, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA, "Q_n"),
    ChannelSpec(POSE_COMMANDED, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA, "Q*_n"),
    ChannelSpec(POSE_REACHED, "foxglove.PoseInFrame", POSE_IN_FRAME_SCHEMA, "measured pose"),
    ChannelSpec(GRID, "foxglove.Grid", GRID_SCHEMA, "the model grid", once=True),
    # New channels go last so the channel ids of older ones stay as they were.
    ChannelSpec(REPLAN, "grc.Replan", REPLAN_SCHEMA, "one per re-plan"),
    ChannelSpec(TRANSFORM, "foxglove.FrameTransform", FRAME_TRANSFORM_SCHEMA, "camera frame in the world"),
    ChannelSpec(CAMERA_CALIBRATION, "foxglove.CameraCalibration", CAMERA_CALIBRATION_SCHEMA,
                "pinhole model of the camera"),
)

BY_TOPIC: dict[str, ChannelSpec] = {spec.topic: spec for spec in CHANNELS}


def required_keys(topic: str) -> tuple[str, ...]:
    """The contract's required top-level keys for ``topic`` (empty for Foxglove channels).

    >>> required_keys(SUMMARY)[:2]
    ('status', 'reason')
    """
    return tuple(BY_TOPIC[topic].schema.get("required", ()))
