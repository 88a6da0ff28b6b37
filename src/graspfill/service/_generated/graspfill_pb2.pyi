from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Intrinsics(_message.Message):
    __slots__ = ("fx", "fy", "cx", "cy", "width", "height")
    FX_FIELD_NUMBER: _ClassVar[int]
    FY_FIELD_NUMBER: _ClassVar[int]
    CX_FIELD_NUMBER: _ClassVar[int]
    CY_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    def __init__(self, fx: _Optional[float] = ..., fy: _Optional[float] = ..., cx: _Optional[float] = ..., cy: _Optional[float] = ..., width: _Optional[int] = ..., height: _Optional[int] = ...) -> None: ...

class Frame(_message.Message):
    __slots__ = ("height", "width", "rgb", "depth", "intrinsics", "T_base_tool", "timestamp")
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    RGB_FIELD_NUMBER: _ClassVar[int]
    DEPTH_FIELD_NUMBER: _ClassVar[int]
    INTRINSICS_FIELD_NUMBER: _ClassVar[int]
    T_BASE_TOOL_FIELD_NUMBER: _ClassVar[int]
    TIMESTAMP_FIELD_NUMBER: _ClassVar[int]
    height: int
    width: int
    rgb: bytes
    depth: bytes
    intrinsics: Intrinsics
    T_base_tool: _containers.RepeatedScalarFieldContainer[float]
    timestamp: float
    def __init__(self, height: _Optional[int] = ..., width: _Optional[int] = ..., rgb: _Optional[bytes] = ..., depth: _Optional[bytes] = ..., intrinsics: _Optional[_Union[Intrinsics, _Mapping]] = ..., T_base_tool: _Optional[_Iterable[float]] = ..., timestamp: _Optional[float] = ...) -> None: ...

class Vector3(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ...) -> None: ...

class HealthRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class HealthReply(_message.Message):
    __slots__ = ("status", "version", "grasps", "holes", "hole_localization", "requests_served")
    STATUS_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    HOLES_FIELD_NUMBER: _ClassVar[int]
    HOLE_LOCALIZATION_FIELD_NUMBER: _ClassVar[int]
    REQUESTS_SERVED_FIELD_NUMBER: _ClassVar[int]
    status: str
    version: str
    grasps: bool
    holes: bool
    hole_localization: bool
    requests_served: int
    def __init__(self, status: _Optional[str] = ..., version: _Optional[str] = ..., grasps: _Optional[bool] = ..., holes: _Optional[bool] = ..., hole_localization: _Optional[bool] = ..., requests_served: _Optional[int] = ...) -> None: ...

class ModelInfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class ModelDescription(_message.Message):
    __slots__ = ("role", "name", "backend", "details")
    class DetailsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: str
        def __init__(self, key: _Optional[str] = ..., value: _Optional[str] = ...) -> None: ...
    ROLE_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    DETAILS_FIELD_NUMBER: _ClassVar[int]
    role: str
    name: str
    backend: str
    details: _containers.ScalarMap[str, str]
    def __init__(self, role: _Optional[str] = ..., name: _Optional[str] = ..., backend: _Optional[str] = ..., details: _Optional[_Mapping[str, str]] = ...) -> None: ...

class ModelInfoReply(_message.Message):
    __slots__ = ("models",)
    MODELS_FIELD_NUMBER: _ClassVar[int]
    models: _containers.RepeatedCompositeFieldContainer[ModelDescription]
    def __init__(self, models: _Optional[_Iterable[_Union[ModelDescription, _Mapping]]] = ...) -> None: ...

class Grasp(_message.Message):
    __slots__ = ("x", "y", "angle", "width", "quality", "length", "has_position", "position", "width_m")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    ANGLE_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    QUALITY_FIELD_NUMBER: _ClassVar[int]
    LENGTH_FIELD_NUMBER: _ClassVar[int]
    HAS_POSITION_FIELD_NUMBER: _ClassVar[int]
    POSITION_FIELD_NUMBER: _ClassVar[int]
    WIDTH_M_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    angle: float
    width: float
    quality: float
    length: float
    has_position: bool
    position: Vector3
    width_m: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., angle: _Optional[float] = ..., width: _Optional[float] = ..., quality: _Optional[float] = ..., length: _Optional[float] = ..., has_position: _Optional[bool] = ..., position: _Optional[_Union[Vector3, _Mapping]] = ..., width_m: _Optional[float] = ...) -> None: ...

class DetectGraspsReply(_message.Message):
    __slots__ = ("grasps", "compute_s")
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    COMPUTE_S_FIELD_NUMBER: _ClassVar[int]
    grasps: _containers.RepeatedCompositeFieldContainer[Grasp]
    compute_s: float
    def __init__(self, grasps: _Optional[_Iterable[_Union[Grasp, _Mapping]]] = ..., compute_s: _Optional[float] = ...) -> None: ...

class Hole(_message.Message):
    __slots__ = ("x1", "y1", "x2", "y2", "confidence", "localized", "point", "axis", "diameter", "method", "localization_error")
    X1_FIELD_NUMBER: _ClassVar[int]
    Y1_FIELD_NUMBER: _ClassVar[int]
    X2_FIELD_NUMBER: _ClassVar[int]
    Y2_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    LOCALIZED_FIELD_NUMBER: _ClassVar[int]
    POINT_FIELD_NUMBER: _ClassVar[int]
    AXIS_FIELD_NUMBER: _ClassVar[int]
    DIAMETER_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    LOCALIZATION_ERROR_FIELD_NUMBER: _ClassVar[int]
    x1: float
    y1: float
    x2: float
    y2: float
    confidence: float
    localized: bool
    point: Vector3
    axis: Vector3
    diameter: float
    method: str
    localization_error: str
    def __init__(self, x1: _Optional[float] = ..., y1: _Optional[float] = ..., x2: _Optional[float] = ..., y2: _Optional[float] = ..., confidence: _Optional[float] = ..., localized: _Optional[bool] = ..., point: _Optional[_Union[Vector3, _Mapping]] = ..., axis: _Optional[_Union[Vector3, _Mapping]] = ..., diameter: _Optional[float] = ..., method: _Optional[str] = ..., localization_error: _Optional[str] = ...) -> None: ...

class DetectHolesReply(_message.Message):
    __slots__ = ("holes", "compute_s")
    HOLES_FIELD_NUMBER: _ClassVar[int]
    COMPUTE_S_FIELD_NUMBER: _ClassVar[int]
    holes: _containers.RepeatedCompositeFieldContainer[Hole]
    compute_s: float
    def __init__(self, holes: _Optional[_Iterable[_Union[Hole, _Mapping]]] = ..., compute_s: _Optional[float] = ...) -> None: ...
