"""The dataset's features: recorded frame keys, their LeRobot names, dtypes, shapes, and the Arrow schema.

One table (:func:`frame_features`) is the source of truth for the writer, ``info.json``, the checker and the
stats. Images are LeRobot ``image`` features: PNG bytes in the parquet files, in the ``{bytes, path}`` struct
that Hugging Face ``datasets.Image`` reads (see docs/dataset.md for why not mp4).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import pyarrow as pa

from twin import spec

FPS = spec.POLICY_HZ
ROBOT_TYPE = "ur7e"
CODEBASE_V3 = "v3.0"
CODEBASE_V21 = "v2.1"
FORMATS = {"v3": CODEBASE_V3, "v2.1": CODEBASE_V21}

JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
STATE_NAMES = (*JOINT_NAMES, "probe_x", "probe_y", "probe_z", "probe_rx", "probe_ry", "probe_rz")
FORCE_NAMES = ("fx", "fy", "fz", "tx", "ty", "tz")
ACTION_NAMES = ("dx", "dy", "dz", "drx", "dry", "drz")
IMAGE_NAMES = ("height", "width", "channels")

# LeRobot's bookkeeping columns, in the order LeRobot lists them.
INDEX_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}


@dataclass(frozen=True)
class Feature:
    """One recorded quantity.

    Attributes:
        key: the key in a recorded frame (``twin.spec`` names, e.g. ``observation/state``).
        name: the LeRobot feature name (``twin.spec.LEROBOT_FEATURES``).
        dtype: ``image``, ``float32`` or ``int64`` (LeRobot's dtype strings).
        shape: the LeRobot shape; images are (height, width, channels). The grey B-mode image is stored as
            three identical channels (see ``frame_features``).
        names: the names of the components (LeRobot ``names``).
    """

    key: str
    name: str
    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None

    @property
    def is_image(self) -> bool:
        return self.dtype == "image"

    @property
    def frame_shape(self) -> tuple[int, ...]:
        """The shape of the value in a recorded frame (the ultrasound is grey (H, W), without channel axis)."""
        if self.key == spec.ULTRASOUND:
            return self.shape[:2]
        if self.shape == (1,):
            return ()
        return self.shape


def frame_features(camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE,
                   us_size: tuple[int, int] = spec.DEFAULT_US_SIZE) -> tuple[Feature, ...]:
    """The recorded features, in column order.

    The ultrasound is grey in the frames but stored as an RGB PNG of three identical channels, because LeRobot
    up to 0.4 (and the v2.1 LeRobot openpi pins) asserts (3, 1, 1) statistics for every feature whose name
    contains "image" when it aggregates statistics (loading v2.1, recording, merging or editing v3.0); it costs
    about a quarter more disk. Loaders take channel 0.

    Args:
        camera_size: (height, width) of the wrist and side RGB images [px].
        us_size: (depth rows, scan-line columns) of the B-mode image [px].
    """
    name = spec.LEROBOT_FEATURES
    ch, cw = camera_size
    uh, uw = us_size
    return (
        Feature(spec.WRIST_IMAGE, name[spec.WRIST_IMAGE], "image", (ch, cw, 3), IMAGE_NAMES),
        Feature(spec.SIDE_IMAGE, name[spec.SIDE_IMAGE], "image", (ch, cw, 3), IMAGE_NAMES),
        # 3 identical channels: LeRobot <= 0.4 requires (3, 1, 1) statistics for every image feature.
        Feature(spec.ULTRASOUND, name[spec.ULTRASOUND], "image", (uh, uw, 3), IMAGE_NAMES),
        Feature(spec.STATE, name[spec.STATE], "float32", (spec.STATE_DIM,), STATE_NAMES),
        Feature(spec.FORCE, name[spec.FORCE], "float32", (spec.FORCE_DIM,), FORCE_NAMES),
        Feature(spec.ACTION, name[spec.ACTION], "float32", (spec.ACTION_DIM,), ACTION_NAMES),
        Feature(spec.STAGE, name[spec.STAGE], "int64", (1,), None),
    )


def info_features(features: tuple[Feature, ...]) -> dict[str, dict]:
    """The ``features`` dict of ``meta/info.json``: every column's dtype, shape and names."""
    out = {f.name: {"dtype": f.dtype, "shape": list(f.shape), "names": list(f.names) if f.names else None}
           for f in features}
    for column, dtype in INDEX_FEATURES.items():
        out[column] = {"dtype": dtype, "shape": [1], "names": None}
    return out


def arrow_type(dtype: str, shape: list[int] | tuple[int, ...]) -> pa.DataType:
    """The Arrow type LeRobot (through ``datasets``) expects for a feature's column."""
    if dtype == "image":
        return pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    scalar = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}[dtype]
    shape = tuple(shape)
    if shape == (1,):
        return scalar
    if len(shape) == 1:
        return pa.list_(scalar, shape[0])  # datasets.Sequence(length=n) is a fixed-size list
    raise ValueError(f"unsupported feature shape {shape} for dtype {dtype}")


def _hf_feature(dtype: str, shape: tuple[int, ...]) -> dict:
    if dtype == "image":
        return {"_type": "Image"}
    if tuple(shape) == (1,):
        return {"dtype": dtype, "_type": "Value"}
    return {"feature": {"dtype": dtype, "_type": "Value"}, "length": int(shape[0]), "_type": "Sequence"}


def data_schema(features: tuple[Feature, ...], with_index: bool = True) -> pa.Schema:
    """The schema of a data file: the features, then timestamp/frame_index (and the global indices).

    The schema carries ``datasets``' feature metadata so readers that infer features from the file (LeRobot
    v2.1's ``load_dataset("parquet")``) decode the PNG structs as images.

    Args:
        features: the recorded features.
        with_index: include ``episode_index``, ``index``, ``task_index`` (the staging files have not got them).
    """
    columns = {f.name: (f.dtype, f.shape) for f in features}
    for column, dtype in INDEX_FEATURES.items():
        if with_index or column in ("timestamp", "frame_index"):
            columns[column] = (dtype, (1,))
    fields = [pa.field(name, arrow_type(dtype, shape)) for name, (dtype, shape) in columns.items()]
    hf = {"info": {"features": {name: _hf_feature(dtype, shape) for name, (dtype, shape) in columns.items()}}}
    return pa.schema(fields, metadata={b"huggingface": json.dumps(hf).encode()})
