"""design.yaml, schema version 1 → pydantic models (as written) → `Design` (SI).

Three steps, each reporting every error it finds:

1. `yamlload` reads the file (YAML 1.2 numbers, duplicate keys rejected);
2. pydantic checks the structure and each value's unit (`DesignFile`,
   ``extra="forbid"``); bare numbers take their unit from the nearest
   ``units:`` block before validation, so the raw model holds ``"431.8 mm"``;
3. with the kinematic model built, the names the design uses (transforms,
   joints, links, feature moves) are checked on the YAML data itself, so
   even a section with other errors gets them; the conversion to SI checks
   the rest (limits within the joint limits, feature coefficients across
   kinds, a sensitivity pose among the workspace poses).

`load_design` raises one `DesignError` listing all of them, one line each,
``design.yaml:48: tolerances.transforms.link1.dalpha: expected an angle such
as '30 arcsec' or '0.01 deg', got '0.05 mm'``.
"""
from __future__ import annotations

import difflib
import hashlib
import math
import re
import types
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, Optional, Union, get_args, get_origin

import numpy as np
import yaml
from pydantic import (BaseModel, ConfigDict, Field, PlainValidator, StrictBool, TypeAdapter,
                      ValidationError, WithJsonSchema, field_validator, model_validator)

from . import limits, units
from .limits import FileTooLarge, read_limited
from .kinematics import KinematicModel, pose_from_xyz_rpy
from .tolerances import ToleranceInput, ToleranceSet
from .yamlload import DesignLoader, DuplicateKeyError, line_of, load, path_to

__all__ = ["load_design", "DesignError", "DesignWarning", "Design", "Workspace", "Spec", "Analysis",
           "SensitivitySettings", "ConvergeSettings", "Drive", "BaseBearing", "Gravity",
           "PointMass", "Cost", "CostOptions", "Calibration", "DesignFile", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
PARAMS = ("dalpha", "dbeta", "dgamma", "da", "db", "dc")   # the model's order per transform
LENGTH_PARAMS = ("da", "db", "dc")


def param_kind(param: str) -> str:
    """'length' for da, db, dc; 'angle' for dalpha, dbeta, dgamma."""
    return "length" if param in LENGTH_PARAMS else "angle"


# ---------------------------------------------------------------- value types
def _shown(value) -> str:
    # control characters escaped: a message is one line, and no terminal codes
    if isinstance(value, str):
        return f"'{value}'" if value.isprintable() else repr(value)
    return repr(value)


# JSON Schema of the values as a design file writes them (`tolerance schema`):
# the validators above are plain functions, which pydantic cannot describe.
_NUM = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_UNUM = r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_UNIT_TEXT = r"[^0-9\s+/±.-].*"        # a unit starts with a letter, µ, %, ° or (
QUANTITY_PATTERN = rf"^\s*{_NUM}\s*(?:{_UNIT_TEXT})?$"
TOLERANCE_PATTERN = (rf"^\s*(?:(?:±|\+/-)\s*{_UNUM}|{_UNUM}|[+-]{_UNUM}\s*/\s*[+-]{_UNUM})"
                     rf"\s*(?:{_UNIT_TEXT})?$")


def _json(schema: dict):
    return WithJsonSchema(schema)


def _quantity_schema(dimension, *, positive=False, nonnegative=False) -> dict:
    d = units.DIMENSIONS[dimension]
    number = {"type": "number"}
    if positive:
        number["exclusiveMinimum"] = 0
    elif nonnegative:
        number["minimum"] = 0
    extra = f" (lengths in {', '.join(dict.fromkeys(units.LENGTH_UNITS.values()))})" \
        if dimension == "length" else ""
    return {"anyOf": [{"type": "string", "pattern": QUANTITY_PATTERN}, number],
            "description": f"{d.what} with its unit, such as {d.example}{extra}; a bare "
                           f"number takes the unit of the nearest `units:` block"}


def _quantity(dimension, *, positive=False, nonnegative=False):
    """A quantity kept as written (``"0.05 mm"``), checked for its dimension."""
    def check(value):
        si = units.parse_quantity(value, dimension)
        if positive and not si > 0:
            raise ValueError(f"must be positive, got {_shown(value)}")
        if nonnegative and not si >= 0:
            raise ValueError(f"must not be negative, got {_shown(value)}")
        return value
    return Annotated[Union[str, float, int], PlainValidator(check),
                     _json(_quantity_schema(dimension, positive=positive,
                                            nonnegative=nonnegative))]


def _tolerance_schema(kind) -> dict:
    example = "'±0.05 mm' or '+0.2/-0.1 mm'" if kind == "length" else \
        "'±30 arcsec' or '+0.02/-0.01 deg'"
    return {"anyOf": [{"type": "string", "pattern": TOLERANCE_PATTERN},
                      {"type": "number", "minimum": 0}],
            "description": f"{'a length' if kind == 'length' else 'an angle'} tolerance such as "
                           f"{example}; 0 removes the parameter"}


def _tolerance(kind):
    def check(value):
        units.parse_tolerance(value, kind)
        return value
    return Annotated[Union[str, float, int], PlainValidator(check), _json(_tolerance_schema(kind))]


def _feature_tolerance(value):
    units.parse_tolerance(value, units.tolerance_kind(value))
    return value


def _number_or_quantity(value):
    """A number, or '<number> <unit>' whose dimension is checked later."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f"expected a number or a quantity such as '0.05 mm', got {_shown(value)}")
    return value


def _unit(dimension):
    what = "length unit: m, cm, mm, µm, nm, in or thou" if dimension == "length" else \
        "angle unit such as deg, arcmin, arcsec, rad or mrad"
    return Annotated[str, PlainValidator(lambda v: units.check_unit(v, dimension)),
                     _json({"type": "string", "description": f"the {what}"})]


Length = _quantity("length")
PositiveLength = _quantity("length", positive=True)
NonNegativeLength = _quantity("length", nonnegative=True)
Angle = _quantity("angle")
NonNegativeAngle = _quantity("angle", nonnegative=True)
PositiveAngle = _quantity("angle", positive=True)
Mass = _quantity("mass", positive=True)
Torque = _quantity("torque", positive=True)
TorsionalStiffness = _quantity("torsional_stiffness", positive=True)
Acceleration = _quantity("acceleration", positive=True)
Fraction = _quantity("fraction", nonnegative=True)
LengthTolerance = _tolerance("length")
AngleTolerance = _tolerance("angle")
FeatureTolerance = Annotated[Union[str, float, int], PlainValidator(_feature_tolerance),
                             _json({"anyOf": [{"type": "string", "pattern": TOLERANCE_PATTERN},
                                              {"type": "number", "minimum": 0}],
                                    "description": "a length or angle tolerance such as "
                                                   "'±0.05 mm' or '±20 arcsec'"})]
_NUMBER_OR_QUANTITY = _json({"anyOf": [{"type": "number"},
                                       {"type": "string", "pattern": QUANTITY_PATTERN}],
                             "description": "a number, or a quantity such as '90 deg'"})
JointValue = Annotated[Union[str, float, int], PlainValidator(_number_or_quantity),
                       _NUMBER_OR_QUANTITY]
Coefficient = Annotated[Union[str, float, int], PlainValidator(_number_or_quantity),
                        _NUMBER_OR_QUANTITY]
Name = Annotated[str, Field(min_length=1, strict=True)]
Real = Annotated[float, Field(strict=True, allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, strict=True, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, strict=True, allow_inf_nan=False)]
Distribution = Literal["normal", "uniform"]
JointType = Literal["revolute", "continuous", "prismatic"]


def _whole(value, minimum: int) -> int:
    """An int ≥ minimum; 1e4 is read as a float (YAML 1.2), so integral floats pass."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        what = "a positive whole number" if minimum > 0 else "a whole number ≥ 0"
        raise ValueError(f"expected {what}, got {_shown(value)}")
    return value


def _whole_schema(minimum, maximum=None, what="a whole number") -> dict:
    # YAML 1.2 reads 1e4 as a float: a whole number, not only an integer
    out = {"type": "number", "multipleOf": 1, "minimum": minimum, "description": what}
    if maximum is not None:
        out["maximum"] = maximum
    return out


Count = Annotated[int, PlainValidator(lambda v: _whole(v, 1)), _json(_whole_schema(1))]
# The counter-based generators key a stream by seed and stream id in 64 bits
# (deviates.stream_key) and the kernels take it as a signed int64.
MAX_SEED = (1 << 62) - 1


def _seed(value):
    value = _whole(value, 0)
    if value > MAX_SEED:
        raise ValueError(f"expected a seed from 0 to 2^62 - 1 = {MAX_SEED}, got {value}")
    return value


Seed = Annotated[int, PlainValidator(_seed),
                 _json(_whole_schema(0, MAX_SEED, "the random seed, 0 … 2^62 - 1"))]
NonNegativeInt = Annotated[int, PlainValidator(lambda v: _whole(v, 0)), _json(_whole_schema(0))]


def _yield(value):
    y = units.parse_quantity(value, "fraction")
    if not 0 < y <= 1:
        raise ValueError(f"expected a yield in (0, 1] such as 0.9973 or '99.73 %', "
                         f"got {_shown(value)}")
    return value


def _power_of_two(value):
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0 or value & (value - 1):
        raise ValueError(f"expected a power of two such as 1024, got {_shown(value)}")
    return value


PowerOfTwo = Annotated[int, PlainValidator(_power_of_two),
                       _json(_whole_schema(1, what="a power of two such as 1024"))]


def _schema_version(value):
    if value != SCHEMA_VERSION or isinstance(value, bool):
        raise ValueError(f"this tool reads schema_version: {SCHEMA_VERSION}, got {_shown(value)}")
    return value


# ---------------------------------------------------------------- units blocks
_SI_UNIT = {"length": "m", "angle": "rad"}


def _block_units(data) -> dict:
    """kind → unit of the ``units:`` block of mapping `data`.

    An invalid unit stands in as the SI unit, so that only the ``units:``
    entry itself is reported rather than every number that uses it.
    """
    block = data.get("units") if isinstance(data, dict) else None
    if not isinstance(block, dict):
        return {}
    out = {}
    for kind in ("length", "angle"):
        if kind in block:
            try:
                out[kind] = units.check_unit(block[kind], kind)
            except ValueError:
                out[kind] = _SI_UNIT[kind]
    return out


def _attach(value, unit):
    if unit is None:
        return value
    if isinstance(value, list):
        return [_attach(v, unit) for v in value]
    if units.is_bare_number(value):
        return f"{str(value).strip()} {unit}"
    return value


def _with_units(data, kinds: dict, block: dict):
    """`data` with the bare numbers of the fields in `kinds` given the block's unit."""
    if not isinstance(data, dict) or not block:
        return data
    out = dict(data)
    for name, kind in kinds.items():
        if name in out:
            out[name] = _attach(out[name], block.get(kind))
    return out


def _joint_kinds(joint) -> dict:
    # offset is θ's constant part, an angle for every joint type: a prismatic
    # DH joint keeps θ constant and moves along d (kinematics.from_dh).
    kind = "length" if isinstance(joint, dict) and joint.get("type") == "prismatic" else "angle"
    return {"d": "length", "a": "length", "alpha": "angle", "offset": "angle", "limits": kind}


_LINK_KINDS = {"a": "length", "b": "length", "c": "length",
               "alpha": "angle", "beta": "angle", "gamma": "angle"}


def _fill_list(data, key, kinds_of):
    block = _block_units(data)
    if block and isinstance(data.get(key), list):
        data = dict(data)
        data[key] = [_with_units(item, kinds_of(item), block) for item in data[key]]
    return data


# ---------------------------------------------------------------- pydantic models
class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Units(_Model):
    length: Optional[_unit("length")] = None
    angle: Optional[_unit("angle")] = None


class _JointBase(_Model):
    name: Optional[Name] = None
    type: JointType = "revolute"

    @field_validator("limits", check_fields=False)
    @classmethod
    def _kind_follows_type(cls, value, info):
        # 'type' is validated first (field order): angles for revolute and
        # continuous joints, lengths for prismatic ones.
        joint_type = info.data.get("type")
        if joint_type is None or value is None:
            return value
        kind = "length" if joint_type == "prismatic" else "angle"
        for v in value:
            units.parse_quantity(v, kind)
        return value


class DHJoint(_JointBase):
    d: Length
    a: Length
    alpha: Angle
    offset: Angle = 0
    limits: Optional[tuple[JointValue, JointValue]] = None


class ShapeJoint(_JointBase):
    limits: Optional[tuple[JointValue, JointValue]] = None


class ShapeLink(_Model):
    a: Length = 0
    b: Length = 0
    c: Length = 0
    alpha: Angle = 0
    beta: Angle = 0
    gamma: Angle = 0


class DHKinematics(_Model):
    convention: Literal["dh", "mdh"]
    units: Optional[Units] = None
    joints: list[DHJoint] = Field(min_length=1)

    @model_validator(mode="before")
    @classmethod
    def _fill_units(cls, data):
        return _fill_list(data, "joints", _joint_kinds)


class ShapeKinematics(_Model):
    convention: Literal["shape"]
    units: Optional[Units] = None
    links: list[ShapeLink] = Field(min_length=2)
    joints: Optional[list[ShapeJoint]] = None

    @model_validator(mode="before")
    @classmethod
    def _fill_units(cls, data):
        data = _fill_list(data, "links", lambda _: _LINK_KINDS)
        return _fill_list(data, "joints", _joint_kinds)

    @model_validator(mode="after")
    def _one_joint_between_links(self):
        n = len(self.links) - 1
        if self.joints is not None and len(self.joints) != n:
            raise ValueError(f"{n + 1} links need {n} joints, got {len(self.joints)}")
        return self


class UrdfKinematics(_Model):
    convention: Literal["urdf"]
    file: Name
    base: Optional[Name] = None
    tip: Optional[Name] = None


Kinematics = Annotated[Union[DHKinematics, ShapeKinematics, UrdfKinematics],
                       Field(discriminator="convention")]


class Placement(_Model):
    xyz: tuple[Length, Length, Length] = (0, 0, 0)
    rpy: tuple[Angle, Angle, Angle] = (0, 0, 0)
    units: Optional[Units] = None

    @model_validator(mode="before")
    @classmethod
    def _fill_units(cls, data):
        return _with_units(data, {"xyz": "length", "rpy": "angle"}, _block_units(data))


class GravityBlock(_Model):
    direction: tuple[Real, Real, Real] = (0.0, 0.0, -1.0)
    g: Acceleration = "9.81 m/s^2"

    @model_validator(mode="after")
    def _direction_not_zero(self):
        if not np.linalg.norm(self.direction) > 0:
            raise ValueError("gravity direction must not be zero")
        return self


class MassBlock(_Model):
    mass: Mass
    com: tuple[Length, Length, Length] = (0, 0, 0)
    units: Optional[Units] = None

    @model_validator(mode="before")
    @classmethod
    def _fill_units(cls, data):
        return _with_units(data, {"com": "length"}, _block_units(data))


class TransformTolerance(_Model):
    """The bands of one transform's six error parameters."""
    dalpha: Optional[AngleTolerance] = None
    dbeta: Optional[AngleTolerance] = None
    dgamma: Optional[AngleTolerance] = None
    da: Optional[LengthTolerance] = None
    db: Optional[LengthTolerance] = None
    dc: Optional[LengthTolerance] = None
    distribution: Optional[Distribution] = None
    k: Optional[PositiveFloat] = None


class MountTolerance(TransformTolerance):
    """A used tool's own mount error δ_u (inputs tools.<u>.da …): the bands
    of a transform's six parameters."""


class UsedToolBlock(Placement):
    """A tool the robot is used with, on the flange like `robot.tool`."""
    mount: MountTolerance = MountTolerance()
    tcp_calibration: Literal["none", "position"] = "none"
    tcp_noise: Optional[NonNegativeLength] = None


class Robot(_Model):
    kinematics: Kinematics
    base: Optional[Placement] = None
    tool: Optional[Placement] = None
    tools: dict[Name, UsedToolBlock] = {}
    gravity: GravityBlock = GravityBlock()
    masses: dict[Name, MassBlock] = {}
    payload: Optional[MassBlock] = None


class Encoder(_Model):
    counts_per_rev: Count
    reduction: PositiveFloat = 1.0


class LinearStiffness(_Model):
    model: Literal["linear"]
    k: TorsionalStiffness


class HarmonicDriveStiffness(_Model):
    model: Literal["harmonic_drive"]
    T1: Torque
    T2: Torque
    K1: TorsionalStiffness
    K2: TorsionalStiffness
    K3: TorsionalStiffness

    @model_validator(mode="after")
    def _t1_below_t2(self):
        if not units.parse_quantity(self.T1, "torque") < units.parse_quantity(self.T2, "torque"):
            raise ValueError(f"T1 must be below T2, got T1 = {_shown(self.T1)}, "
                             f"T2 = {_shown(self.T2)}")
        return self


class DriveBlock(_Model):
    encoder: Optional[Encoder] = None
    stiffness: Optional[Annotated[Union[LinearStiffness, HarmonicDriveStiffness],
                                  Field(discriminator="model")]] = None

    @model_validator(mode="after")
    def _something_given(self):
        if self.encoder is None and self.stiffness is None:
            raise ValueError("a drive needs an encoder, a stiffness or both")
        return self


class BaseBearingBlock(_Model):
    moment_stiffness: TorsionalStiffness


class DefaultTolerance(_Model):
    length: Optional[LengthTolerance] = None
    angle: Optional[AngleTolerance] = None
    distribution: Distribution = "normal"
    k: PositiveFloat = 3.0


class FeatureBlock(_Model):
    tolerance: FeatureTolerance
    moves: dict[Name, Coefficient] = Field(min_length=1)
    distribution: Optional[Distribution] = None
    k: Optional[PositiveFloat] = None


class LengthCost(_Model):
    a: NonNegativeFloat = 0.0
    b: PositiveLength


class AngleCost(_Model):
    a: NonNegativeFloat = 0.0
    b: PositiveAngle


class CostOption(_Model):
    tolerance: FeatureTolerance          # a band of the input's kind, "±0.01 deg"
    cost: NonNegativeFloat


class InputCost(_Model):
    """One input's cost: a + b/t (b in the input's unit), or discrete options."""
    a: NonNegativeFloat = 0.0
    b: Optional[Coefficient] = None
    options: Optional[list[CostOption]] = Field(None, min_length=1)


class Costs(_Model):
    length: Optional[LengthCost] = None
    angle: Optional[AngleCost] = None
    inputs: dict[Name, InputCost] = {}


class Tolerances(_Model):
    default: Optional[DefaultTolerance] = None
    transforms: dict[Name, TransformTolerance] = {}
    features: dict[Name, FeatureBlock] = {}
    costs: Optional[Costs] = None


JointLimits = dict[Name, tuple[JointValue, JointValue]]


class WorkspaceBlock(_Model):
    poses: Count = 256
    sampling: Literal["random", "sobol", "grid"] = "sobol"
    limits: JointLimits = {}


class SpecBlock(_Model):
    accuracy: PositiveLength
    metric: Literal["max", "rms", "p95"] = "max"
    yield_: Annotated[Union[float, str], PlainValidator(_yield), _json(
        {"anyOf": [{"type": "number", "exclusiveMinimum": 0, "maximum": 1},
                   {"type": "string", "pattern": QUANTITY_PATTERN}],
         "description": "the share of robots that must meet the accuracy, such as 0.9973 "
                        "or '99.73 %'"})] = Field(0.9973, alias="yield")
    after_calibration: Optional[PositiveLength] = None
    regression_margin: Optional[Fraction] = None
    applies_to: Literal["both", "calibrated", "uncalibrated"] = "both"

    @model_validator(mode="after")
    def _calibrated_needs_a_promise(self):
        if self.applies_to == "calibrated" and self.after_calibration is None:
            raise ValueError("applies_to: calibrated needs after_calibration (the promise "
                             "for calibrated robots)")
        return self


class ConvergeBlock(_Model):
    ci: Annotated[float, Field(gt=0, lt=1, strict=True)] = 0.02
    top: Count = 5
    max_n: PowerOfTwo = 16384


class SensitivityBlock(_Model):
    method: Literal["sobol", "rbd_fast"] = "sobol"
    n: Optional[PowerOfTwo] = None
    converge: Optional[ConvergeBlock] = None
    output: Literal["metric", "rms", "pose"] = "metric"
    pose: Optional[NonNegativeInt] = None
    coordinate: Optional[Literal["x", "y", "z", "norm"]] = None
    groups: list[Literal["transform", "kind", "feature"]] = []

    @model_validator(mode="after")
    def _consistent(self):
        if self.n is not None and self.converge is not None:
            raise ValueError("give either n or converge, not both")
        if self.output == "pose" and self.pose is None:
            raise ValueError("output: pose needs pose: <index of a workspace pose>")
        if self.output != "pose" and (self.pose is not None or self.coordinate is not None):
            raise ValueError(f"pose and coordinate apply to output: pose, "
                             f"not output: {self.output}")
        if len(set(self.groups)) != len(self.groups):
            raise ValueError(f"groups must not repeat, got {list(self.groups)}")
        return self


class AnalysisBlock(_Model):
    samples: Count = 10000
    seed: Seed = 0
    sensitivity: Optional[SensitivityBlock] = None


class NoiseBlock(_Model):
    position: NonNegativeLength
    orientation: Optional[NonNegativeAngle] = None


class Instrument(Placement):
    known: StrictBool = True


class PoseSelection(_Model):
    select: Literal["optimised", "random"] = "optimised"
    index: Literal["O1", "O2", "O3", "O4", "O5"] = "O1"
    candidates: Count = 2000


class CalibrationBlock(_Model):
    measurements: Count = 80
    measure: Literal["position", "pose"] = "position"
    noise: NoiseBlock
    instrument: Instrument = Instrument()
    poses: PoseSelection = PoseSelection()
    limits: JointLimits = {}
    identify_compliance: StrictBool = False
    validation_poses: Count = 1000
    robots: Count = 1000
    max_robots: Count = 4096       # cap of the growing calibrated population
    tool: Name = "tool"             # the measured point: robot.tool or a used tool (checked in _build)

    @model_validator(mode="after")
    def _orientation_noise_for_pose(self):
        if self.measure == "pose" and self.noise.orientation is None:
            raise ValueError("measure: pose needs noise.orientation")
        return self


class DesignFile(_Model):
    """design.yaml, schema version 1, as written (lengths in the file's units)."""

    schema_version: Annotated[int, PlainValidator(_schema_version),
                              _json({"const": SCHEMA_VERSION})]
    name: Name
    robot: Robot
    drives: dict[Name, DriveBlock] = {}
    base_bearing: Optional[BaseBearingBlock] = None
    tolerances: Tolerances
    workspace: WorkspaceBlock = WorkspaceBlock()
    spec: SpecBlock
    analysis: AnalysisBlock = AnalysisBlock()
    calibration: Optional[CalibrationBlock] = None


def design_json_schema() -> dict:
    """The JSON Schema (2020-12) of design.yaml as a file writes it: values as
    numbers or strings with their units, tolerances in their ± and +a/-b
    forms; for editors that complete and check a design as it is typed."""
    schema = DesignFile.model_json_schema(by_alias=True)
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema",
              "$id": f"https://robot-tolerance/design.schema.v{SCHEMA_VERSION}.json",
              **schema}
    schema["title"] = f"design.yaml, schema version {SCHEMA_VERSION}"
    return schema


# ---------------------------------------------------------------- SI results
@dataclass(frozen=True, eq=False)
class Workspace:
    """n_poses joint configurations drawn inside `limits`, (n_joints, 2) [rad or m]."""
    n_poses: int
    sampling: str
    limits: np.ndarray


@dataclass(frozen=True)
class Spec:
    accuracy: float                        # [m]
    metric: str                            # max | rms | p95
    yield_required: float
    after_calibration: Optional[float] = None    # [m]
    regression_margin: Optional[float] = None    # fraction, 0.05 for 5 %
    applies_to: str = "both"                     # both | calibrated | uncalibrated: which bind


@dataclass(frozen=True)
class ConvergeSettings:
    ci: float
    top: int
    max_n: int


@dataclass(frozen=True)
class SensitivitySettings:
    method: str                            # sobol | rbd_fast
    n: Optional[int]                       # None when converging
    converge: Optional[ConvergeSettings]
    output: str                            # metric | rms | pose
    pose: Optional[int]                    # index into the workspace poses
    coordinate: Optional[str]              # x | y | z | norm, with output pose
    groups: tuple


@dataclass(frozen=True)
class Analysis:
    samples: int
    seed: int
    sensitivity: Optional[SensitivitySettings] = None


@dataclass(frozen=True)
class Drive:
    """A joint's drive. params (SI): {'k'} [N·m/rad] for linear;
    {'T1', 'T2'} [N·m] and {'K1', 'K2', 'K3'} [N·m/rad] for harmonic_drive."""
    joint: str
    joint_index: int
    counts_per_rev: Optional[int]
    reduction: Optional[float]
    stiffness_model: Optional[str]         # linear | harmonic_drive | None (rigid)
    params: dict

    @property
    def resolution(self) -> Optional[float]:
        """Joint angle per encoder count, 2π / (counts · reduction) [rad]."""
        if self.counts_per_rev is None:
            return None
        return 2.0 * math.pi / (self.counts_per_rev * self.reduction)


@dataclass(frozen=True)
class BaseBearing:
    moment_stiffness: float                # [N·m/rad]


@dataclass(frozen=True, eq=False)
class Gravity:
    direction: np.ndarray                  # (3,) unit vector in the mounting frame
    g: float                               # [m/s²]

    @property
    def vector(self) -> np.ndarray:
        return self.g * self.direction


@dataclass(frozen=True, eq=False)
class PointMass:
    """A link's mass; `index` is the joint whose frame holds `com` (payload: n)."""
    name: str
    index: int
    mass: float                            # [kg]
    com: np.ndarray                        # (3,) [m]


@dataclass(frozen=True)
class Cost:
    """Allocation cost a + b / t of a tolerance ±t; b in the tolerance's SI unit."""
    a: float
    b: float


@dataclass(frozen=True)
class CostOptions:
    """Discrete options of one tolerance: half widths t (SI, increasing) and their costs."""
    half_widths: tuple
    costs: tuple


@dataclass(frozen=True, eq=False)
class Calibration:
    measurements: int
    measure: str                           # position | pose
    noise_position: float                  # σ per axis [m]
    noise_orientation: Optional[float]     # σ per axis [rad]
    instrument_known: bool
    T_instrument_base: np.ndarray          # (4, 4) mounting frame in the instrument frame
    pose_select: str                       # optimised | random
    observability_index: str               # O1 … O5
    candidates: int
    limits: np.ndarray                     # (n_joints, 2) region measured in [rad or m]
    identify_compliance: bool
    validation_poses: int
    robots: int
    max_robots: int = 4096                 # the population grows up to it (decisions.grow)
    tool: str = "tool"                     # the measured point: robot.tool, or a robot.tools name


def _standard_gravity():
    return Gravity(np.array([0.0, 0.0, -1.0]), 9.81)


@dataclass(frozen=True, eq=False)
class Design:
    """A validated design in SI units; `raw` is the `DesignFile` as written."""
    name: str
    path: Path
    sha256: str
    model: KinematicModel
    tolerances: ToleranceSet
    workspace: Workspace
    spec: Spec
    analysis: Analysis
    raw: Optional[DesignFile] = None
    gravity: Gravity = field(default_factory=_standard_gravity)
    masses: tuple = ()                     # PointMass per link
    payload: Optional[PointMass] = None
    drives: tuple = ()                     # Drive per listed joint
    base_bearing: Optional[BaseBearing] = None
    calibration: Optional[Calibration] = None
    costs: dict = field(default_factory=dict)   # 'length' | 'angle' | input name → Cost, CostOptions
    tools: tuple = ()                      # tools.UsedTool per robot.tools entry
    tool_mounts: Optional[ToleranceSet] = None   # their mount inputs tools.<u>.*


# ---------------------------------------------------------------- errors
class DesignWarning(UserWarning):
    """Something valid but probably not meant ('design.yaml:12: tolerances:
    …'); the CLI prints it, the analysis goes on."""


def _warn(shown, line, path, message):
    where = shown if line is None else f"{shown}:{line}"
    warnings.warn(DesignWarning(f"{where}: warning: {path}: {message}"), stacklevel=3)


class DesignError(ValueError):
    """Everything wrong with a design file.

    errors : list of (path, line, message); path dotted with [i] for list
        indices ('' for the file itself), line 1-based or None.
    """

    def __init__(self, file, errors):
        self.file = str(file)
        self.errors = list(errors)
        super().__init__("\n".join(self._line(*e) for e in self.errors))

    def _line(self, path, line, message):
        where = self.file if line is None else f"{self.file}:{line}"
        return f"{where}: {path}: {message}" if path else f"{where}: {message}"


def _dotted(path) -> str:
    out = ""
    for e in path:
        if isinstance(e, int) and not isinstance(e, bool):
            out += f"[{e}]"
        elif isinstance(e, str) and re.fullmatch(r"[^\W\d]\w*", e):
            out += f".{e}" if out else e
        else:
            out += f"[{e!r}]"
    return out


class _Errors:
    """(path, message) pairs collected while converting to SI."""

    def __init__(self):
        self.items = []

    def add(self, path, message):
        self.items.append((tuple(path), str(message)))

    def guard(self, path, fn, *args, **kwargs):
        """fn(*args, **kwargs), or None with its ValueError recorded at `path`."""
        try:
            return fn(*args, **kwargs)
        except ValueError as e:
            self.add(path, e)
            return None


def _names(names) -> str:
    return ", ".join(names)


def _unknown(what, name, valid) -> str:
    close = difflib.get_close_matches(str(name), list(valid), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {what} {name!r}{hint} (expected one of: {_names(valid)})"


# ---- pydantic errors → (path, message)
_DISCRIMINATORS = ("convention", "model")


def _clean_loc(loc, data) -> tuple:
    """pydantic's loc as a path through the YAML data: union tags and '[key]' dropped."""
    path, node = [], data
    for i, e in enumerate(loc):
        if isinstance(node, dict) and e in node:
            path.append(e)
            node = node[e]
        elif isinstance(node, list) and isinstance(e, int) and 0 <= e < len(node):
            path.append(e)
            node = node[e]
        elif isinstance(node, dict) and any(node.get(k) == e for k in _DISCRIMINATORS):
            continue   # the tag of a discriminated union, not a key
        elif i == len(loc) - 1 and isinstance(e, str) and e != "[key]" and isinstance(node, dict):
            path.append(e)   # a missing field, reported at its parent's line
    return tuple(path)


def _concrete(tp, node):
    """Unwrap Optional/Annotated; pick a discriminated union's member by the data."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            if len(members) == 1:
                tp = members[0]
                continue
            for m in members:
                if isinstance(m, type) and issubclass(m, BaseModel) and isinstance(node, dict):
                    for k in _DISCRIMINATORS:
                        f = m.model_fields.get(k)
                        if f is not None and node.get(k) in get_args(f.annotation):
                            return m
            return None
        else:
            return tp


def _keys_at(path, data) -> list:
    """The keys the model allows in the mapping at `path` (empty if unknown)."""
    tp, node = DesignFile, data
    for e in path:
        tp = _concrete(tp, node)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            fields = {f.alias or n: f for n, f in tp.model_fields.items()}
            if e not in fields:
                return []
            tp = fields[e].annotation
        elif get_origin(tp) in (dict, list, tuple):
            tp = get_args(tp)[-1 if get_origin(tp) is dict else 0]
        else:
            return []
        try:
            node = node[e]
        except (KeyError, IndexError, TypeError):
            node = None
    tp = _concrete(tp, node)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return [f.alias or n for n, f in tp.model_fields.items()]
    return []


def _pydantic_error(err, data):
    """One pydantic error as (path, message) in the design's terms."""
    kind, ctx = err["type"], err.get("ctx", {})
    path = _clean_loc(err["loc"], data)
    if kind == "value_error":
        return path, str(ctx["error"])
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        path = path + (ctx["discriminator"].strip("'"),)
        if kind == "union_tag_not_found":
            return path, "missing required field"
        return path, f"expected one of {ctx['expected_tags']}, got {ctx['tag']!r}"
    if kind == "missing":
        return path, "missing required field"
    if kind == "extra_forbidden":
        allowed = _keys_at(path[:-1], data)
        return path, _unknown("key", path[-1], allowed) if allowed else f"unknown key {path[-1]!r}"
    if kind == "literal_error":
        return path, f"expected {ctx['expected']}, got {_shown(err['input'])}"
    msg = err["msg"][:1].lower() + err["msg"][1:]
    value = err.get("input")
    if isinstance(value, (str, int, float, bool)) or value is None:
        msg += f", got {_shown(value)}"
    return path, msg


# ---------------------------------------------------------------- SI conversion
def _si(value, dimension):
    return units.parse_quantity(value, dimension)


def _pose(block: Optional[Placement]):
    if block is None:
        return None
    return pose_from_xyz_rpy([_si(v, "length") for v in block.xyz],
                             [_si(v, "angle") for v in block.rpy])


def _human(value, kind) -> str:
    return f"{math.degrees(value):g} deg" if kind == "angle" else f"{value * 1e3:g} mm"


def _joint_kind(joint_type) -> str:
    return "length" if joint_type == "prismatic" else "angle"


def _joint_table(joints, path, err):
    """(names, types, offsets, limits) of YAML joints; limits default ±180° for
    revolute and continuous joints and are required for prismatic ones."""
    names, types_, offsets, limits = [], [], [], []
    for i, j in enumerate(joints):
        name = j.name if j.name is not None else f"J{i + 1}"
        if name in names:
            err.add(path + (i, "name"), f"duplicate joint name {name!r}")
        names.append(name)
        types_.append(j.type)
        kind = _joint_kind(j.type)
        offsets.append(_si(getattr(j, "offset", 0), "angle"))
        if j.limits is None:
            if j.type == "prismatic":
                err.add(path + (i, "limits"), "a prismatic joint needs limits, "
                                              "such as ['0 mm', '500 mm']")
            limits.append((-math.pi, math.pi))
            continue
        lo, hi = (_si(v, kind) for v in j.limits)
        if not lo < hi:
            err.add(path + (i, "limits"), f"the lower limit must be below the upper one, "
                                          f"got [{_shown(j.limits[0])}, {_shown(j.limits[1])}]")
        limits.append((lo, hi))
    return names, types_, offsets, np.array(limits, dtype=float)


def _urdf_field(message: str) -> str:
    """The kinematics key a URDF error is about: the frames, or the file itself."""
    if "tip link" in message or "several tips" in message:
        return "tip"
    return "base" if "base link" in message else "file"


def _build_model(robot: Robot, design_dir: Path, err: _Errors):
    """The KinematicModel of `robot`, or None with the reasons in `err`."""
    kin, path = robot.kinematics, ("robot", "kinematics")
    tool = _pose(robot.tool)
    if kin.convention == "urdf":
        file = Path(kin.file)
        file = file if file.is_absolute() else design_dir / file
        if not file.is_file():
            err.add(path + ("file",), f"URDF file not found: {file}")
            return None
        try:
            return KinematicModel.from_urdf(file, base=kin.base, tip=kin.tip, tool=tool,
                                            mount=_pose(robot.base))
        except ValueError as e:
            err.add(path + (_urdf_field(str(e)),), e)
            return None
    base, before = _pose(robot.base), len(err.items)
    if kin.convention == "shape":
        links = np.array([[_si(getattr(link, k), _LINK_KINDS[k]) for k in _LINK_KINDS]
                          for link in kin.links])
        kw = {}
        if kin.joints is not None:
            names, types_, _, limits = _joint_table(kin.joints, path + ("joints",), err)
            kw = dict(joint_types=types_, limits=limits, joint_names=names)
        if len(err.items) > before:
            return None
        return err.guard(path, KinematicModel.from_shape, links, base=base, tool=tool, **kw)
    names, types_, offsets, limits = _joint_table(kin.joints, path + ("joints",), err)
    if len(err.items) > before:
        return None
    d, a, alpha = ([_si(getattr(j, k), dim) for j in kin.joints]
                   for k, dim in (("d", "length"), ("a", "length"), ("alpha", "angle")))
    build = KinematicModel.from_dh if kin.convention == "dh" else KinematicModel.from_mdh
    return err.guard(path, build, d, a, alpha, offset=offsets, joint_types=types_,
                     limits=limits, joint_names=names, base=base, tool=tool)


def _names_model(data, design_dir: Path, err):
    """The kinematic model of a robot section that failed validation, for its
    names only: built from the kinematics block when that validates (base and
    tool left out), else the names the block's joint list implies."""
    kin_data = _mapping(data, "robot", "kinematics")
    try:
        kin = TypeAdapter(Kinematics).validate_python(kin_data)
    except ValidationError:
        kin = None
    if kin is not None:
        return _build_model(Robot.model_construct(kinematics=kin, base=None, tool=None),
                            design_dir, err)
    joints, links = kin_data.get("joints"), kin_data.get("links")
    if kin_data.get("convention") in ("dh", "mdh") and isinstance(joints, list) and joints:
        n = len(joints)
    elif kin_data.get("convention") == "shape" and isinstance(links, list) and len(links) >= 2:
        n = len(links) - 1
    else:
        return None
    given = joints if isinstance(joints, list) and len(joints) == n else [None] * n
    names = [j["name"] if isinstance(j, dict) and isinstance(j.get("name"), str) and j["name"]
             else f"J{i + 1}" for i, j in enumerate(given)]
    return types.SimpleNamespace(
        n_joints=n, aliases={}, joint_names=tuple(names),
        transform_names=tuple(["base"] + [f"link{i}" for i in range(1, n)] + ["tool"]))


def _transform(model, name) -> Optional[str]:
    """Canonical transform name of `name` (aliases allowed), or None."""
    canonical = model.aliases.get(name, name)
    return canonical if canonical in model.transform_names else None


def _link_index(model) -> dict:
    """Link name → index of the joint whose frame it is (masses: link1 … link{n}
    and, for URDF robots, the link names)."""
    n = model.n_joints
    index = {f"link{i}": i for i in range(1, n + 1)}
    # a centre of mass is given in the joint's frame: only the link that is
    # that frame (a group's first), not the fixed-joint links folded into it
    heads = {g[0] for g in getattr(model, "link_groups", ())}
    for alias, canonical in model.aliases.items():
        if heads and alias not in heads:
            continue
        index.setdefault(alias, n if canonical == "tool"
                         else model.transform_names.index(canonical))
    return index


def _mapping(data, *keys) -> dict:
    for k in keys:
        data = data.get(k) if isinstance(data, dict) else None
    return data if isinstance(data, dict) else {}


def _split_move(key):
    """(transform, parameter) of a feature's moves key, or None if malformed."""
    transform, dot, param = key.rpartition(".")
    return (transform, param) if dot and transform and param in PARAMS else None


def _check_names(data, model, err):
    """Every name the design uses for a transform, joint or link must exist.

    Runs on the YAML data itself, so that names are checked even in a
    section with other errors.
    """
    transforms = list(model.transform_names) + [a for a in model.aliases
                                                if a not in model.transform_names]
    given_as = {}
    for name in _mapping(data, "tolerances", "transforms"):
        path = ("tolerances", "transforms", name)
        canonical = _transform(model, name) if isinstance(name, str) else None
        if canonical is None:
            err.add(path, _unknown("transform", name, transforms))
        elif canonical in given_as:
            err.add(path, f"{name!r} names the same transform as {given_as[canonical]!r}")
        else:
            given_as[canonical] = name
    for fname, feature in _mapping(data, "tolerances", "features").items():
        path = ("tolerances", "features", fname)
        if isinstance(fname, str) and "." in fname:
            err.add(path, f"a feature name must not contain '.', which parameter names use, "
                          f"got {fname!r}")
        for key in _mapping(feature, "moves"):
            parts = _split_move(key) if isinstance(key, str) else None
            if parts is None:
                err.add(path + ("moves", key), f"expected '<transform>.<parameter>' with a "
                                               f"parameter among {_names(PARAMS)}, got {key!r}")
            elif _transform(model, parts[0]) is None:
                err.add(path + ("moves", key), _unknown("transform", parts[0], transforms))
    for section in (("workspace", "limits"), ("calibration", "limits"), ("drives",)):
        for name in _mapping(data, *section):
            if name not in model.joint_names:
                err.add(section + (name,), _unknown("joint", name, model.joint_names))
    links = _link_index(model)
    for name in _mapping(data, "robot", "masses"):
        if name not in links:
            err.add(("robot", "masses", name), _unknown("link", name, list(links)))


def _feature_input(name, f: FeatureBlock, default, model, path, err):
    """One feature input; coefficients in SI (m/rad or rad/m across kinds)."""
    kind = units.tolerance_kind(f.tolerance)
    coefficients = {}
    for key, c in f.moves.items():
        kp = path + ("moves", key)
        transform, param = _split_move(key) or (None, None)
        canonical = None if transform is None else _transform(model, transform)
        if canonical is None:
            continue   # reported by _check_names
        pkind = param_kind(param)
        if pkind == kind:
            value = err.guard(kp, _si, c, "dimensionless")
        elif units.is_bare_number(c) and float(c) != 0.0:
            example = "'0.3 m/rad'" if pkind == "length" else "'0.1 deg/mm'"
            err.add(kp, f"a feature with {'an angle' if kind == 'angle' else 'a length'} "
                        f"tolerance moving {'a length' if pkind == 'length' else 'an angle'} "
                        f"parameter needs a unit on its coefficient, such as {example}, got {c!r}")
            continue
        else:
            value = err.guard(kp, _si, c, f"{pkind}_per_{kind}")
        if value is None:
            continue
        pname = f"{canonical}.{param}"
        if pname in coefficients:
            err.add(kp, f"moves {pname} twice")
        coefficients[pname] = value
    low, high = units.parse_tolerance(f.tolerance, kind)
    if (low, high) == (0.0, 0.0):
        return None
    return ToleranceInput(name, kind, f.distribution or default.distribution, low, high,
                          k=default.k if f.k is None else f.k, coefficients=coefficients,
                          feature=True, text=str(f.tolerance))


def _build_tolerances(tol: Tolerances, model, err):
    """ToleranceSet: one input per non-zero toleranced parameter, in the model's
    order, then one per feature; and the allocation costs."""
    default = tol.default or DefaultTolerance()
    chosen = {}   # parameter name → (text, distribution, k)
    for pname in model.param_names:
        text = default.length if param_kind(pname.rsplit(".", 1)[1]) == "length" else default.angle
        if text is not None:
            chosen[pname] = (text, default.distribution, default.k)
    for name, block in tol.transforms.items():
        canonical = _transform(model, name)
        if canonical is None:
            continue   # reported by _check_names
        dist = block.distribution or default.distribution
        k = default.k if block.k is None else block.k
        for p in PARAMS:
            text = getattr(block, p)
            if text is not None:
                chosen[f"{canonical}.{p}"] = (text, dist, k)
    inputs = []
    for pname in model.param_names:
        if pname not in chosen:
            continue
        text, dist, k = chosen[pname]
        kind = param_kind(pname.rsplit(".", 1)[1])
        low, high = units.parse_tolerance(text, kind)
        if (low, high) != (0.0, 0.0):   # a zero tolerance removes the parameter
            inputs.append(ToleranceInput(pname, kind, dist, low, high, k=k,
                                         coefficients={pname: 1.0}, text=str(text)))
    for name, f in tol.features.items():
        inp = _feature_input(name, f, default, model, ("tolerances", "features", name), err)
        if inp is not None:
            inputs.append(inp)
    costs = {}
    if tol.costs is not None:
        for kind in ("length", "angle"):
            c = getattr(tol.costs, kind)
            if c is not None:
                costs[kind] = Cost(float(c.a), _si(c.b, kind))
        costs.update(_input_costs(tol.costs.inputs, inputs, err))
    return ToleranceSet(tuple(inputs), tuple(model.param_names)), costs


def _build_tools(robot: Robot, tol, err):
    """UsedTool per `robot.tools` entry (placement relative to the measured
    tool frame) and the ToleranceSet of their mounts (own parameters
    tools.<u>.dalpha … dc; `tolerances.default` does not reach them)."""
    from .tools import UsedTool
    default = (tol.default if tol is not None else None) or DefaultTolerance()
    T_tool = _pose(robot.tool) if robot.tool is not None else np.eye(4)
    tools, inputs, params = [], [], []
    for name, block in robot.tools.items():
        if "." in name:
            err.add(("robot", "tools", name), f"a tool name must not contain '.', got {name!r}")
            continue
        m = block.mount
        dist = m.distribution or default.distribution
        k = default.k if m.k is None else m.k
        for p in PARAMS:
            pname = f"tools.{name}.{p}"
            params.append(pname)
            text = getattr(m, p)
            if text is None:
                continue
            kind = param_kind(p)
            low, high = units.parse_tolerance(text, kind)
            if (low, high) != (0.0, 0.0):
                inputs.append(ToleranceInput(pname, kind, dist, low, high, k=k,
                                             coefficients={pname: 1.0}, text=str(text)))
        tools.append(UsedTool(name, np.linalg.solve(T_tool, _pose(block)), len(tools),
                              block.tcp_calibration,
                              0.0 if block.tcp_noise is None else _si(block.tcp_noise, "length")))
    return tuple(tools), ToleranceSet(tuple(inputs), tuple(params))


def _input_costs(given, inputs, err) -> dict:
    """tolerances.costs.inputs: name → Cost (a + b/t) or CostOptions."""
    by_name = {inp.name: inp for inp in inputs}
    out = {}
    for name, c in given.items():
        where = ("tolerances", "costs", "inputs", name)
        inp = by_name.get(name)
        if inp is None:
            err.add(where, _unknown("tolerance input", name, by_name))
            continue
        if (c.b is None) == (c.options is None):
            err.add(where, "give either b (cost a + b/t) or options (a list of "
                           "{tolerance, cost}), not both or neither")
            continue
        if c.b is not None:
            b = err.guard(where + ("b",), _si, c.b, inp.kind)
            if b is not None and not b > 0:
                err.add(where + ("b",), f"must be positive, got {c.b!r}")
            elif b is not None:
                out[name] = Cost(float(c.a), float(b))
            continue
        rows = []
        for i, o in enumerate(c.options):
            band = err.guard(where + ("options", i, "tolerance"), units.parse_tolerance,
                             o.tolerance, inp.kind)
            if band is not None:
                t = 0.5 * (band[1] - band[0])
                if not t > 0:
                    err.add(where + ("options", i, "tolerance"), "an option needs a band wider "
                                                                 "than 0")
                rows.append((t, float(o.cost)))
        ts = [t for t, _ in rows]
        if len(rows) == len(c.options) and all(t > 0 for t in ts):
            if len(set(ts)) != len(ts):
                err.add(where + ("options",), "two options have the same band")
            else:
                rows.sort()
                out[name] = CostOptions(tuple(t for t, _ in rows), tuple(k for _, k in rows))
    return out


def _narrowed_limits(model, block: dict, path, err) -> np.ndarray:
    """The model's joint limits, narrowed joint by joint by `block`."""
    limits = np.array(model.limits, dtype=float)
    for name, values in block.items():
        p = path + (name,)
        if name not in model.joint_names:
            continue   # reported by _check_names
        i = model.joint_names.index(name)
        kind = _joint_kind(model.joint_types[i])
        lo, hi = (err.guard(p + (k,), _si, v, kind) for k, v in enumerate(values))
        if lo is None or hi is None:
            continue
        if not lo < hi:
            err.add(p, f"the lower limit must be below the upper one, got "
                       f"[{_shown(values[0])}, {_shown(values[1])}]")
            continue
        jlo, jhi = limits[i]
        slack = 1e-9 * max(1.0, abs(jlo), abs(jhi))   # limits written in other units round
        # A range reaching past the joint's own limits is cut to them (the
        # joint cannot go there); one that does not overlap them is an error.
        lo, hi = max(lo, jlo), min(hi, jhi)
        if not lo < hi - slack:
            err.add(p, f"[{_shown(values[0])}, {_shown(values[1])}] does not overlap {name}'s "
                       f"limits [{_human(jlo, kind)}, {_human(jhi, kind)}]")
            continue
        limits[i] = (lo, hi)
    return limits


def _build_drives(drives: dict, model, err) -> tuple:
    out = []
    for name, block in drives.items():
        if name not in model.joint_names:
            continue   # reported by _check_names
        i = model.joint_names.index(name)
        enc, stiff = block.encoder, block.stiffness
        params = {}
        if stiff is not None:
            params = {k: _si(getattr(stiff, k), "torque" if k.startswith("T")
                             else "torsional_stiffness")
                      for k in ("k", "T1", "T2", "K1", "K2", "K3") if hasattr(stiff, k)}
        out.append(Drive(name, i, None if enc is None else enc.counts_per_rev,
                         None if enc is None else float(enc.reduction),
                         None if stiff is None else stiff.model, params))
    return tuple(out)


def _point_mass(name, index, block: MassBlock) -> PointMass:
    return PointMass(name, index, _si(block.mass, "mass"),
                     np.array([_si(v, "length") for v in block.com]))


def _build_masses(robot: Robot, model) -> tuple:
    index = _link_index(model)
    return tuple(_point_mass(name, index[name], block)
                 for name, block in robot.masses.items() if name in index)


def _check_measured_tool(name, robot: Robot, err) -> None:
    """calibration.tool: the measured point is robot.tool ('tool') or one of
    robot.tools (a tracker target or probe the robot is measured at); any
    other name is an error."""
    if name == "tool" or name in robot.tools:
        return
    err.add(("calibration", "tool"), _unknown("measured point", name,
                                              ["tool"] + list(robot.tools)))


def _build_calibration(cal: CalibrationBlock, model, err) -> Calibration:
    inst = cal.instrument
    return Calibration(
        measurements=cal.measurements, measure=cal.measure,
        noise_position=_si(cal.noise.position, "length"),
        noise_orientation=None if cal.noise.orientation is None
        else _si(cal.noise.orientation, "angle"),
        instrument_known=inst.known, T_instrument_base=_pose(inst),
        pose_select=cal.poses.select, observability_index=cal.poses.index,
        candidates=cal.poses.candidates,
        limits=_narrowed_limits(model, cal.limits, ("calibration", "limits"), err),
        identify_compliance=cal.identify_compliance,
        validation_poses=cal.validation_poses, robots=cal.robots, max_robots=cal.max_robots,
        tool=cal.tool)


def _build_analysis(an: AnalysisBlock, workspace: Optional[WorkspaceBlock], err) -> Analysis:
    s, settings = an.sensitivity, None
    if s is not None:
        if s.pose is not None and workspace is not None and s.pose >= workspace.poses:
            err.add(("analysis", "sensitivity", "pose"),
                    f"pose {s.pose} is not among the {workspace.poses} workspace poses "
                    f"(0 … {workspace.poses - 1})")
        converge = None if s.converge is None else \
            ConvergeSettings(s.converge.ci, s.converge.top, s.converge.max_n)
        n = s.n if s.n is not None or converge is not None else 1024
        settings = SensitivitySettings(
            s.method, n, converge, s.output, s.pose,
            (s.coordinate or "norm") if s.output == "pose" else None, tuple(s.groups))
    return Analysis(an.samples, an.seed, settings)


def _build_spec(spec: SpecBlock) -> Spec:
    return Spec(
        accuracy=_si(spec.accuracy, "length"), metric=spec.metric,
        yield_required=_si(spec.yield_, "fraction"),
        after_calibration=None if spec.after_calibration is None
        else _si(spec.after_calibration, "length"),
        regression_margin=None if spec.regression_margin is None
        else _si(spec.regression_margin, "fraction"), applies_to=spec.applies_to)


def _build(data: dict, sections: dict, design_dir: Path, err: _Errors) -> dict:
    """SI pieces of the sections that validated; errors go to `err`."""
    out = {}
    robot = sections.get("robot")
    model = None if robot is None else _build_model(robot, design_dir, err)
    if model is not None:
        _check_names(data, model, err)
    elif robot is None:
        # robot has errors of its own (a mass, the tool): its kinematics still
        # tell which names exist, so a wrong name is reported in the same pass
        names = _names_model(data, design_dir, err)
        if names is not None:
            _check_names(data, names, err)
    if "spec" in sections:
        out["spec"] = _build_spec(sections["spec"])
    if "analysis" in sections:
        out["analysis"] = _build_analysis(sections["analysis"], sections.get("workspace"), err)
    if model is None:
        return out
    out["model"] = model
    out["gravity"] = Gravity(np.asarray(robot.gravity.direction, float)
                             / np.linalg.norm(robot.gravity.direction),
                             _si(robot.gravity.g, "acceleration"))
    out["masses"] = _build_masses(robot, model)
    if robot.payload is not None:
        out["payload"] = _point_mass("payload", model.n_joints, robot.payload)
    if "tolerances" in sections:
        out["tolerances"], out["costs"] = _build_tolerances(sections["tolerances"], model, err)
    if robot.tools:
        out["tools"], out["tool_mounts"] = _build_tools(robot, sections.get("tolerances"), err)
    if "workspace" in sections:
        ws = sections["workspace"]
        out["workspace"] = Workspace(ws.poses, ws.sampling, _narrowed_limits(
            model, ws.limits, ("workspace", "limits"), err))
    if "drives" in sections:
        out["drives"] = _build_drives(sections["drives"], model, err)
    bearing = sections.get("base_bearing")
    if bearing is not None:
        out["base_bearing"] = BaseBearing(_si(bearing.moment_stiffness, "torsional_stiffness"))
    if sections.get("calibration") is not None:
        _check_measured_tool(sections["calibration"].tool, robot, err)
        out["calibration"] = _build_calibration(sections["calibration"], model, err)
    return out


# ---------------------------------------------------------------- loading
_SECTION_ADAPTERS = {f.alias or n: TypeAdapter(f.annotation)
                     for n, f in DesignFile.model_fields.items()}


def _valid_sections(data: dict) -> dict:
    """The sections that validate on their own, so that checks needing the
    kinematic model still run when another section has errors."""
    out = {}
    for name, f in DesignFile.model_fields.items():
        key = f.alias or name
        if key not in data:
            if not f.is_required():
                out[key] = f.get_default(call_default_factory=True)
            continue
        try:
            out[key] = _SECTION_ADAPTERS[key].validate_python(data[key])
        except ValidationError:
            pass   # already reported by the whole-file validation
    return out


def _read(path: Path, shown: str):
    """(text, sha256) of the file, or DesignError; a file beyond
    `limits.DESIGN_YAML` is refused before it is read."""
    try:
        raw = read_limited(path, limits.DESIGN_YAML, "a design file")
    except FileTooLarge as e:
        raise DesignError(shown, [("", None, str(e))]) from None
    except FileNotFoundError:
        raise DesignError(shown, [("", None, "design file not found")]) from None
    except IsADirectoryError:
        raise DesignError(shown, [("", None, "is a directory, not a design file")]) from None
    except OSError as e:
        raise DesignError(shown, [("", None, f"cannot read the design file: "
                                             f"{e.strerror or e}")]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise DesignError(shown, [("", None, f"not UTF-8 text (byte {e.start})")]) from None
    return text, hashlib.sha256(raw).hexdigest()


def _parse(text: str, shown: str):
    """(data, root node) of the YAML text, or DesignError with the line."""
    try:
        return load(text)
    except DuplicateKeyError as e:
        # Composing succeeds (duplicates are found while constructing): the
        # node tree gives the duplicate's field path.
        path = path_to(yaml.compose(text, Loader=DesignLoader), e.problem_mark) or ()
        problem = e.problem.replace("found duplicate key", "duplicate key")
        raise DesignError(shown, [(_dotted(path), e.problem_mark.line + 1, problem)]) from None
    except yaml.reader.ReaderError as e:
        # no mark: the reader checks the characters before any parsing
        line = text.count("\n", 0, e.position) + 1
        column = e.position - text.rfind("\n", 0, e.position)
        code = e.character if isinstance(e.character, int) else ord(e.character)
        what = "a NUL byte (is this a binary file?)" if code == 0 else f"the character U+{code:04X}"
        raise DesignError(shown, [("", line, f"{what} is not allowed in YAML (column {column})")]) \
            from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        context = f" ({e.context})" if e.context else ""
        message = f"YAML syntax error: {e.problem or 'invalid YAML'}{context}"
        raise DesignError(shown, [("", None if mark is None else mark.line + 1, message)]) from None
    except yaml.YAMLError as e:
        raise DesignError(shown, [("", None, f"YAML error: {e}")]) from None


def load_design(path) -> Design:
    """Read, validate and convert a design file to SI.

    Parameters
    ----------
    path : str or Path
        The design file; a URDF file it names is found relative to it.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        With every error found: file, YAML, structure, units, names.
    """
    path, shown = Path(path), str(path)
    text, sha256 = _read(path, shown)
    data, root = _parse(text, shown)
    if not isinstance(data, dict):
        got = "an empty file" if data is None else f"a {type(data).__name__}"
        raise DesignError(shown, [("", 1, f"expected a mapping with schema_version: "
                                          f"{SCHEMA_VERSION}, name, robot, …, got {got}")])
    problems = []
    try:
        raw = DesignFile.model_validate(data)
        sections = {(f.alias or n): getattr(raw, n) for n, f in DesignFile.model_fields.items()}
    except ValidationError as e:
        raw = None
        problems = [_pydantic_error(x, data) for x in e.errors()]
        sections = _valid_sections(data)
    err = _Errors()
    built = _build(data, sections, path.parent, err)
    problems += err.items
    if problems:
        rows = [(_dotted(p), line_of(root, p), m) for p, m in problems]
        rows.sort(key=lambda r: r[1] or 0)
        raise DesignError(shown, rows)
    for p, message in _doubts(data, built):
        _warn(shown, line_of(root, p), _dotted(p), message)
    return Design(name=raw.name, path=path, sha256=sha256, raw=raw, **built)


def _doubts(data, built) -> list:
    """(path, message) of what is valid but probably not meant: no non-zero
    tolerance at all, a revolute joint's limits beyond one turn either way."""
    out = []
    if built["tolerances"].n_inputs == 0:
        out.append((("tolerances",), "every tolerance is zero or none is given: each simulated "
                                      "robot is the nominal one, and only the drives (if "
                                      "any) make an error"))
    model = built["model"]
    for i, (t, (lo, hi)) in enumerate(zip(model.joint_types, model.limits)):
        if t == "revolute" and max(abs(lo), abs(hi)) > math.pi * (2 + 1e-9):
            path = ("robot", "kinematics", "file") if model.convention == "urdf" \
                else ("robot", "kinematics", "joints", i, "limits")
            out.append((path, f"joint {model.joint_names[i]!r} turns beyond ±360° "
                              f"([{math.degrees(lo):g}°, {math.degrees(hi):g}°]): the poses "
                              f"sample the same angles again past one turn"))
    return out
