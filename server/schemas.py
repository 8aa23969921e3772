"""Request and response models of the HTTP API (pydantic; used at the edge only).

Joint vectors are in the request's ``units`` (``move``, the default, or ``rad``).
The field names are the contract of ``docs/api.md``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, model_validator

from roombots.model.constants import Connection

Units = Literal["move", "rad"]
JointValue = Annotated[float, Field(ge=-1.0e4, le=1.0e4, allow_inf_nan=False)]
JointVector = Annotated[list[JointValue], Field(min_length=6, max_length=6)]
Coordinate = Annotated[int, Field(ge=-(2**31), le=2**31)]
Box = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
MilestoneIdIn = Annotated[StrictInt, Field(ge=0, le=2**31)]
MilestoneName = Annotated[str, Field(min_length=1, max_length=200)]
MilestoneSpec = JointVector | MilestoneIdIn | MilestoneName
"""A milestone given by joint vector (in the request's units), id or unique name."""
ConnectionName = Annotated[
    Connection, Field(description="connection type between the two modules")
]


class Strict(BaseModel):
    """Base of request models: unknown fields are an error, not ignored."""

    model_config = ConfigDict(extra="forbid")


class Occupancy(Strict):
    """Occupied boxes of the grid: a list of boxes or a hex bitset (exactly one of them)."""

    boxes: Annotated[list[Box], Field(max_length=100_000)] | None = Field(
        None, description="occupied boxes [[i, j, k], ...] (root frame, inside the grid)"
    )
    bits: Annotated[str, Field(max_length=100_000)] | None = Field(
        None, description="hex bitset: bit ((k-kmin)*ny + (j-jmin))*nx + (i-imin), LSB first"
    )

    @model_validator(mode="after")
    def _one_form(self) -> Occupancy:
        if (self.boxes is None) == (self.bits is None):
            raise ValueError("expected exactly one of 'boxes' or 'bits'")
        return self


# --- responses -----------------------------------------------------------------


class GridOut(BaseModel):
    lo: list[int]
    shape: list[int]
    n_bits: int
    n_hex: int


class InfoOut(BaseModel):
    model_hash: str
    schema_version: int | str
    box_size: float
    grid: GridOut
    connections: list[str]
    counts: dict[str, dict[str, int]]
    build: dict[str, Any]
    cloud_settings: dict[str, Any] = {}
    """The cloud parameters the database was built with (``CloudSettings.key()``)."""
    building: list[str] = []
    """Connection types a first start is still building (their routes answer 503)."""
    fallback: dict[str, Any] = {}
    """The online fallback of /v1/path: its budget, the fine levels the database holds
    (``stored_levels``) and the fine clouds loaded or computed so far per connection."""


class MilestoneOut(BaseModel):
    id: int
    q_move: list[float]
    q_rad: list[float]
    name: str = Field(description="unique name: kind/joint vector in move units, "
                      "e.g. U/0,0,1,1,0,0")
    shape: str = Field(description="shape family name (the pattern of element boxes; "
                       "shared by many milestones)")
    kind: str
    element_boxes: list[list[int]]


class MilestonesOut(BaseModel):
    connection: str
    count: int
    milestones: list[MilestoneOut]


class SelfCollisionOut(BaseModel):
    submodules: list[int]
    time_s: float


class CloudOut(BaseModel):
    connection: str
    units: Units
    from_: list[float] = Field(alias="from")
    to: list[float]
    from_id: int | None = Field(None, description="milestone id of 'from', if it is one")
    to_id: int | None = Field(None, description="milestone id of 'to', if it is one")
    boxes: list[list[int]]
    bits: str | None = Field(
        description="the cloud as a hex bitset over the grid; null if it leaves the grid"
    )
    size: int
    duration_s: float
    self_collision: SelfCollisionOut | Literal[False]
    source: Literal["database", "computed"]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class CheckIn(Strict):
    """A move (``from`` and ``to``) or a path of joint vectors, checked against an occupancy."""

    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    from_: JointVector | None = Field(None, alias="from")
    to: JointVector | None = None
    path: Annotated[list[JointVector], Field(min_length=2, max_length=1024)] | None = None
    occupancy: Occupancy

    model_config = ConfigDict(extra="forbid", populate_by_name=True, json_schema_extra={
        "examples": [{"connection": "SRS", "units": "move", "from": [0, 0, 0, 0, 0, 0],
                      "to": [0, 0, 1, 1, 0, 0], "occupancy": {"boxes": [[1, 0, 2]]}}]})

    @model_validator(mode="after")
    def _one_form(self) -> CheckIn:
        move = self.from_ is not None or self.to is not None
        if move and self.path is not None:
            raise ValueError("expected either 'from' and 'to' or 'path', not both")
        if self.path is None and (self.from_ is None or self.to is None):
            raise ValueError("expected 'from' and 'to', or 'path' (at least 2 joint vectors)")
        return self

    def joint_path(self) -> list[list[float]]:
        if self.path is not None:
            return self.path
        assert self.from_ is not None and self.to is not None
        return [self.from_, self.to]


class SegmentOut(BaseModel):
    from_: list[float] = Field(alias="from")
    to: list[float]
    free: bool
    colliding_boxes: list[list[int]]
    size: int
    duration_s: float
    self_collision: SelfCollisionOut | Literal[False]
    source: Literal["database", "computed"]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class CheckOut(BaseModel):
    free: bool
    segments: list[SegmentOut]


class PathIn(Strict):
    """A path query between two milestones."""

    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    start: MilestoneSpec = Field(description="start milestone: a joint vector (in units), a "
                                 "milestone id or a unique milestone name (GET /v1/milestones)")
    goal: MilestoneSpec = Field(description="goal milestone: a joint vector (in units), a "
                                "milestone id or a unique milestone name")
    occupancy: Occupancy
    cost: Literal["time", "volume", "hops"] = "time"
    algorithm: Literal["astar", "report"] = "astar"
    resolution: Literal["roadmap", "fine", "auto"] = Field(
        "auto", description="roadmap: the stored roadmap only; fine: the online fallback (lazy "
        "A* over the fine lattice plus the roadmap's edges, bounded by ROOMBOTS_FALLBACK_MS); "
        "auto: the roadmap, then the fallback when the roadmap has no path")

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"connection": "SRS", "units": "move", "start": [0, 0, 0, 0, 0, 0],
                      "goal": [0, 0, 1, 1, 0, 0], "occupancy": {"boxes": [[1, 0, 2]]},
                      "cost": "time", "algorithm": "astar"}]})


class StepOut(BaseModel):
    from_: list[float] = Field(alias="from")
    to: list[float]
    from_id: int | None = Field(description="milestone id, null for a fine-lattice node")
    to_id: int | None
    cloud: list[list[int]]
    duration_s: float

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class PathOut(BaseModel):
    status: Literal["found", "no_path", "invalid_start", "invalid_goal", "start_blocked",
                    "goal_blocked", "limit_reached"] = Field(
        description="found, no_path, invalid_start, invalid_goal, start_blocked, "
        "goal_blocked or limit_reached (the search stopped at its expansion limit)")
    algorithm: str
    cost_kind: str
    path: list[list[float]]
    milestone_ids: list[int | None] = Field(
        description="milestone id of each node of the path (null for a fine-lattice node)")
    milestone_names: list[str] = Field(description="unique name of each milestone of the path "
                                       "(fine/<joint pattern> for a fine-lattice node)")
    steps: list[StepOut]
    cost: float | None
    optimal: bool = Field(description="the cost is proved the least (astar); false for the "
                          "report's greedy search and when nothing was found")
    duration_s: float
    edges_checked: int
    elapsed_ms: float
    verified: bool = Field(description="every step re-checked against the occupancy")
    resolution: Literal["roadmap", "fine", "auto"] = Field(
        "auto", description="the resolution asked for")
    level: Literal["roadmap", "fine"] = Field(
        "roadmap", description="the level that answered: the stored roadmap or the fine "
        "fallback")
    searched: str = Field("", description="the search space of the answer; for no_path, the "
                          "one proved to hold no path")


class FKIn(Strict):
    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    q: JointVector

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"connection": "SRS", "units": "move", "q": [0, 0, 1, 1, 0, 0]}]})


class PoseTarget(Strict):
    position: Annotated[list[Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)]],
                        Field(min_length=3, max_length=3)]
    rotation: Annotated[
        list[Annotated[list[Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)]],
                       Field(min_length=3, max_length=3)]],
        Field(min_length=3, max_length=3),
    ]


class ReachTarget(Strict):
    reach: Annotated[list[Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)]],
                     Field(min_length=7, max_length=7)] = Field(
        description="the 7 arguments of the reach instruction: box i j k, side sx sy sz, roll"
    )


class IKIn(Strict):
    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    target: ReachTarget | PoseTarget
    seed: JointVector | None = None
    position_tolerance: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] | None = None
    orientation_tolerance: Annotated[float, Field(gt=0, le=3.2, allow_inf_nan=False)] | None = (
        None
    )

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"connection": "SRS", "target": {"reach": [1, 0, 0, 0, 0, -1, 0]}}]})


class IKOut(BaseModel):
    status: str
    q: list[float] = Field(description="the joint vector found, in the request's units")
    q_rad: list[float]
    q_move: list[float]
    position_error: float
    orientation_error: float
    iterations: int
    from_shape: bool
    shape_index: int | None = Field(description="shape-table row when from_shape")
    reason: str
    elapsed_ms: float
    target: list[list[float]] = Field(description="the target frame (4 x 4, root frame)")


class FrameOut(BaseModel):
    position: list[float]
    rotation: list[list[float]]


class EndConnectorOut(BaseModel):
    position: list[float]
    normal: list[float]
    rotation: list[list[float]]


class SubmoduleOut(BaseModel):
    centre: list[float]
    rotation: list[list[float]]


class FKOut(BaseModel):
    connection: str
    q_rad: list[float]
    q_move: list[float]
    element_boxes: list[list[int]]
    element_centres: list[list[float]]
    end_connector: EndConnectorOut
    submodules: list[SubmoduleOut]
    connectors: dict[str, FrameOut] = Field(description="by name, e.g. '0:C0X' (module:name)")


class ProgramIn(Strict):
    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    text: Annotated[str, Field(max_length=200_000)] = Field(
        description="the program: one instruction per line (step, lock, unlock, move, reach, "
        "movebw, reachbw, plate, grab, release, with VC/Line/Plate suffixes)")
    occupancy: Occupancy | None = Field(
        None, description="occupied boxes of the program frame (the root frame at the start)")
    q_start: JointVector | None = Field(None, description="start joint vector (default 0)")

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"connection": "SRS", "text": "lock 0 C0X\nmove 0 0 1 1 0 0\nstep 10\n",
                      "occupancy": {"boxes": [[1, 0, 2]]}}]})


class ProgramMoveOut(BaseModel):
    line: int
    instruction: str
    phase: str | None = Field(description="approach phase of the move, if any")
    from_: list[float] = Field(alias="from", description="start joints, request units")
    to: list[float]
    t_start: float
    duration_s: float
    root: str = Field(description="the locked end during the move: C0X or C3X")
    root2world: list[list[float]] = Field(description="the move's root frame in the program "
                                          "frame (4 x 4)")
    cloud: list[list[int]] | None = Field(description="boxes swept, the move's root frame")
    self_collision: bool | SelfCollisionOut
    free: bool | None = Field(description="free in the posted occupancy (None: none posted)")
    colliding_boxes: list[list[int]]
    plate: int | None
    plate_boxes: list[list[int]]

    model_config = ConfigDict(populate_by_name=True, serialize_by_alias=True)


class ProgramTrajectoryOut(BaseModel):
    times: list[float]
    q: list[list[float]] = Field(description="joints at every servo step, request units")
    roots: list[int] = Field(description="0 while C0X is the root, 1 while C3X is")


class ProgramLockOut(BaseModel):
    line: int
    time_s: float
    module: int
    connector: str
    locked: bool
    root: str


class ProgramApproachOut(BaseModel):
    line: int
    instruction: str
    method: str
    used: str
    status: str
    docking_angle: float | None
    direct_docking_angle: float | None
    message: str


class ProgramPlateEventOut(BaseModel):
    line: int
    time_s: float
    plate: int
    action: str
    plate2world: list[list[float]]
    connector: int | None


class ProgramPlateOut(BaseModel):
    index: int
    line: int
    plate2world: list[list[float]]
    held_by: int | None


class ProgramIssueOut(BaseModel):
    line: int | None
    kind: str
    message: str


class ProgramOut(BaseModel):
    """The one view of a program result (``roombots program --json`` prints the same)."""

    connection: str
    units: str
    duration_s: float
    free: bool | None
    ok: bool
    trajectory: ProgramTrajectoryOut
    locks: list[ProgramLockOut]
    moves: list[ProgramMoveOut]
    approaches: list[ProgramApproachOut]
    plate_events: list[ProgramPlateEventOut]
    plates: list[ProgramPlateOut]
    issues: list[ProgramIssueOut]
    final_root: str
    final_root2world: list[list[float]]
    elapsed_ms: float


class ErrorItem(BaseModel):
    loc: list[str]
    msg: str
    type: str


class ErrorOut(BaseModel):
    """Every 4xx/5xx body: ``detail`` names the field and says what was expected."""

    detail: str
    errors: list[ErrorItem] | None = Field(
        None, description="request validation errors, one per field (422 only)")


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorOut, "description": "a body that is not JSON"},
    401: {"model": ErrorOut, "description": "missing or wrong bearer token"},
    422: {"model": ErrorOut, "description": "malformed request: detail names the field"},
    413: {"description": "body larger than the limit (ROOMBOTS_MAX_BODY_BYTES)",
          "content": {"text/plain": {"schema": {"type": "string"}}}},
    503: {"model": ErrorOut, "description": "database not open or unusable"},
}


class HealthOut(BaseModel):
    status: str


class LiftPlateIn(Strict):
    """A large plate lying on the floor under box ``at`` (see docs/lift.md)."""

    size: Annotated[list[Annotated[float, Field(allow_inf_nan=False)]],
                    Field(min_length=3, max_length=3)] = [0.44, 0.22, 0.0016]
    at: Annotated[list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]],
                  Field(min_length=3, max_length=3)]
    roll: Annotated[int, Field(ge=-1000, le=1000)] = 0
    passive_roll: Annotated[bool, Field(strict=True)] | None = Field(
        None, description="a hardware proposal: each plate connector on a passive revolute "
        "joint about its normal, the grip constrains position and normal only (5-D); the "
        "answer's passive_roll gives the joints' angles (docs/lift.md)")


class LiftRobotIn(Strict):
    """A robot of the pair: foothold (fixed connector, site) and joints at the start."""

    fixed: Literal["C0X", "C3X", "c0x", "c3x"] = "C0X"
    site: Annotated[list[Coordinate], Field(min_length=7, max_length=7)]
    q: JointVector = [0.0] * 6
    connector: Literal["y-", "y+", "z-", "z+"] | None = None


class LiftTargetIn(Strict):
    """``{lift, carry?, turn?}`` (m, m, rad), ``{poses}`` (plate2world 4x4) or ``{program}``."""

    lift: Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)] | None = None
    carry: Annotated[list[Annotated[float, Field(ge=-10, le=10, allow_inf_nan=False)]],
                     Field(min_length=2, max_length=2)] | None = None
    turn: Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)] | None = None
    poses: Annotated[list[list[list[float]]], Field(min_length=1, max_length=64)] | None = None
    program: Annotated[str, Field(max_length=20000)] | None = None
    allow_regrip: bool | None = Field(
        None, description="with {lift, carry?, turn?}: when the robots' footholds cannot do "
        "it, plan it in legs with walks between them (docs/lift.md, 'Lift in legs')")
    max_stances: Annotated[int, Field(ge=1, le=64)] | None = Field(
        None, description="with allow_regrip: full plans of stance pairs tried per leg "
        "(default 8)")
    carry_step: Annotated[float, Field(gt=0, le=0.06, allow_inf_nan=False)] | None = Field(
        None, description="with allow_regrip: carry legs of exactly this length (m; the "
        "remainder last), e.g. 0.055 (half a box); default: equal legs of at most 5 cm")
    walk_filter: bool | None = Field(
        None, description="with allow_regrip: skip stance pairs no walk reaches before "
        "planning them in full")
    backtrack: Annotated[int, Field(ge=0, le=16)] | None = Field(
        None, description="with allow_regrip: how many times a leg with no plan may send "
        "the planner back to the earlier legs' next plans (default 0: leg by leg)")

    @model_validator(mode="after")
    def _one_kind(self) -> LiftTargetIn:
        kinds = [self.lift is not None, self.poses is not None, self.program is not None]
        if sum(kinds) != 1:
            raise ValueError("target: expected exactly one of lift, poses or program")
        return self


class LiftIn(Strict):
    connection: ConnectionName = Connection.SRS
    units: Units = "move"
    room: dict[str, Any] = Field(description="the room {shape, solid, sites} (docs/room.md)")
    plate: LiftPlateIn
    robots: Annotated[list[LiftRobotIn], Field(min_length=2, max_length=2)]
    target: LiftTargetIn
    clouds: bool = True


class LiftTrajectoryOut(BaseModel):
    times: list[float]
    q: list[list[list[float]]] = Field(description="[T][2][6] servo vectors, request units")


class LiftErrorOut(BaseModel):
    position_m: float | None
    angle_rad: float | None


class LiftPhaseOut(BaseModel):
    name: str
    t_start: float
    t_end: float
    line: int | None


class LiftCloudOut(BaseModel):
    t_start: float
    t_end: float
    robots: list[list[list[int]]]
    plate: list[list[int]]


class LiftOut(BaseModel):
    status: Literal["ok", "out_of_reach", "no_consistent_ik", "collision",
                    "violation_over_tolerance"]
    reason: str
    units: str
    trajectory: LiftTrajectoryOut | None = Field(
        None, description="a single lift (absent in a lift in legs: see legs)")
    grip: list[float] | None = None
    plate_poses: list[list[list[float]]] | None = None
    key_poses: list[list[list[float]]] | None = None
    max_constraint_error: LiftErrorOut
    connectors: list[str] | None = None
    grip_rolls: list[int] | None = None
    phases: list[LiftPhaseOut] | None = None
    clouds: list[LiftCloudOut] | None = None
    collisions: list[str] | None = None
    program: str
    solve_time_s: float
    regrip: bool | None = Field(None, description="only with target.allow_regrip: whether "
                                "the answer is a lift in legs")
    legs: list[dict[str, Any]] | None = Field(
        None, description="a lift in legs: each leg's lift (the fields above) with its plate "
        "and the robots' footholds")
    regrips: list[dict[str, Any]] | None = Field(
        None, description="a lift in legs: per regrip, each robot's move back to a milestone, "
        "its walk (the steps of POST /v1/walk), the end it unlocks, its new foothold")
    passive_roll: dict[str, Any] | None = Field(
        None, description="only with plate.passive_roll: angles_rad [T][2] (each plate "
        "connector's passive joint at every servo step), range_rad [2][2], and what "
        "max_constraint_error.angle_rad measures (the angle between the normals)")
