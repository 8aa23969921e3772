"""The viewer: a viser server whose GUI is a client of the supervisor's HTTP API.

``start_viewer(server_url, port)`` starts it without blocking and returns a
:class:`ViewerHandle` (``.url``, ``.stop()``, ``.app``). The GUI lets people choose the
connection type, the start and goal shapes (named shapes of ``/v1/milestones`` or the six
joints in move units), edit obstacles (click boxes, presets, clear), find a path
(``/v1/path``), show the cloud of start -> goal (``/v1/cloud``), run a program
(``/v1/programs``) and play the result. Every request failure is shown in the GUI's
status panel and kept in :attr:`ViewerState.last_error`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from roombots import model
from roombots.model.constants import FloatArray, IntArray
from viewer.animation import (
    Player,
    Timeline,
    timeline_from_moves,
    timeline_from_path,
    timeline_from_program,
)
from viewer.client import (
    CloudReply,
    GridInfo,
    LiftReply,
    Milestone,
    PathReply,
    ProgramReply,
    SupervisorClient,
    SupervisorError,
)
from viewer.fleet_panel import FleetPanel
from viewer.obstacles import PRESETS, preset_boxes
from viewer.picking import pick_box
from viewer.scene import RobotScene
from viewer.walk_panel import WalkPanel

DEFAULT_PROGRAM = """# move units: S joints in 2π/3, M joints in π/2
move 0 0 1 1 0 0
step 30
move 0 0 0 0 0 0
"""
CUSTOM = "(custom joints)"
PLATE_DEMO = """# report 2.5: lift the plate under box (1, 0, 0), put it down at (-1, 0, 0)
plate 1 0 0
movePlate 0 0 1 1 0 0
grab
move 0 0 0 0 0 0
movePlate 0 0 -1 -1 0 0
release
move 0 0 0 0 0 0
"""


@dataclass(frozen=True)
class PlateDemo:
    """The plate demo: its program, and (for the hand-over) where metamodule B stands.

    Attributes:
        program: instruction text run by metamodule A (the one rooted at the origin).
        b_root2world: B's root frame (4, 4), or ``None`` without a second metamodule.
        obstacles: boxes (N, 3) A must not sweep (the floor, B), or ``None``: keep them.
        note: where the program comes from.
    """

    program: str
    b_root2world: FloatArray | None
    obstacles: IntArray | None
    note: str


def plate_demo() -> PlateDemo:
    """The model package's hand-over of report 2.5 when it can build one, else a lift."""
    from roombots.programs.handover import handover_program

    try:
        h = handover_program()
    except ValueError as exc:  # the synthesiser found no feasible hand-over: a simple lift
        return PlateDemo(PLATE_DEMO, None, None, f"the built-in lift (hand-over: {exc})")
    return PlateDemo(str(h.program), np.asarray(h.b_root2world, dtype=np.float64),
                     np.asarray(h.occupancy_a, dtype=np.int64).reshape(-1, 3),
                     "the hand-over of roombots.programs.handover")


LIFT_DEMO_PROGRAM = """lift 0.2
turn -8
lift -0.14
carry 0 0.03
put
"""
"""The cooperative lift demo (issue 16): the largest lift, turn and carry the fixed footholds
allow together (docs/lift.md, "What the geometry allows")."""
LIFT_DEMO_GRIP_ABOVE: tuple[float, ...] = (-0.582339001, 1.443815421, 1.337634435,
                                           -2.495153643, 0.127230015, -0.570949614)
"""Both robots' start joints (rad): their free end connectors 4 cm above their plate
connectors (symmetric stance: the same joints); they come down, lock, lift, unlock, depart."""


@dataclass(frozen=True)
class LiftDemo:
    """The cooperative lift demo: the ``POST /v1/lifts`` request (room frame) and where the
    room is drawn: room box ``origin`` (3,) at the viewer's box (0, 0, -1) + (0, 0, 1), i.e.
    the room's floor row on the viewer's floor row ``k = -1``.

    Attributes:
        body: the request, units rad.
        origin: room box drawn at the viewer's box (0, 0, 0), shape (3,).
        roots: each robot's root frame in the room (4, 4), shape (2, 4, 4).
        plate_size: (lx, ly, t) in m.
    """

    body: dict[str, Any]
    origin: IntArray
    roots: FloatArray
    plate_size: tuple[float, float, float]

    def room2viewer(self) -> FloatArray:
        """(4, 4): room coordinates to the viewer's world (a translation by whole boxes)."""
        t = np.eye(4)
        t[:3, 3] = -self.origin * model.BOX
        return t


def lift_demo() -> LiftDemo:
    """Two metamodules on C0X floor sites 1.5 boxes beyond the connectors of a 0.44 × 0.22
    plate lying under room box (6, 3, 1) (docs/lift.md's working set-up)."""
    from roombots.room import builders
    from roombots.room.footholds import Foothold, cloud2world
    from roombots.room.room import Room

    room = builders.floor(Room.empty((13, 7, 6)))
    sites = ((3, 3, 1, 0, 0, -1, 1), (9, 3, 1, 0, 0, -1, 3))
    roots = np.stack([cloud2world(Foothold.on(room, "C0X", s)).matrix() for s in sites])
    size = (0.44, 0.22, 0.0016)
    body: dict[str, Any] = {
        "connection": "SRS", "units": "rad", "room": room.to_json(),
        "plate": {"size": list(size), "at": [6.0, 3, 1]},
        "robots": [{"fixed": "C0X", "site": list(s), "q": list(LIFT_DEMO_GRIP_ABOVE)}
                   for s in sites],
        "target": {"program": LIFT_DEMO_PROGRAM},
    }
    return LiftDemo(body, np.array([6, 3, 1], dtype=np.int64), roots, size)


def timeline_from_lift(reply: LiftReply, origin: npt.ArrayLike) -> Timeline:
    """Robot 0's joints over the lift's servo steps (robot 1's and the plate's are read from
    the reply by sample), one step per cloud chunk whose cloud is both robots' and the
    plate's boxes moved by ``-origin`` (3,) into the viewer's boxes."""
    o = np.asarray(origin, dtype=np.int64)
    starts = np.array([c.t_start for c in reply.clouds], dtype=np.float64)
    clouds = tuple(np.concatenate([c.robots[0], c.robots[1], c.plate]).reshape(-1, 3) - o
                   for c in reply.clouds)
    step = (np.searchsorted(starts, reply.times, side="right") - 1).clip(0) if len(starts) \
        else np.zeros(len(reply.times), dtype=np.int64)
    return Timeline(times=reply.times, q=reply.q[:, 0], step=step.astype(np.int64),
                    step_starts=starts, step_clouds=clouds, label="lift")


@dataclass(frozen=True)
class ViewerSettings:
    """Defaults of the viewer."""

    start_move: tuple[float, ...] = (0, 0, 0, 0, 0, 0)
    goal_move: tuple[float, ...] = (0, 0, 1, 1, 0, 0)
    connect_retries: int = 60
    """Attempts (one per ``connect_interval_s``) to reach the supervisor at start."""
    connect_interval_s: float = 0.5
    request_timeout_s: float = 60.0
    default_preset: str = "floor only"


@dataclass
class ViewerState:
    """What the viewer knows and last did (read by tests and the status panel)."""

    connected: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    grid: GridInfo | None = None
    connection: str = model.DEFAULT_CONNECTION.value
    milestones: list[Milestone] = field(default_factory=list)
    last_path: PathReply | None = None
    last_cloud: CloudReply | None = None
    last_program: ProgramReply | None = None
    last_lift: LiftReply | None = None
    last_error: str | None = None
    requests: int = 0
    status: str = "connecting"


class ViewerApp:
    """The GUI and scene of one viser server, talking to one supervisor."""

    def __init__(
        self, server: viser.ViserServer, client: SupervisorClient,
        settings: ViewerSettings = ViewerSettings(),
    ) -> None:
        self.server = server
        self.client = client
        self.settings = settings
        self.state = ViewerState()
        self._busy = threading.Lock()
        self._names: dict[str, tuple[float, ...]] = {}
        self._lift: tuple[LiftDemo, LiftReply] | None = None
        self._lift_robot: int | None = None
        self.scene: RobotScene | None = None
        self.player = Player(self._on_frame)
        self._build_gui()
        self._connector = threading.Thread(target=self._connect, name="viewer-connect",
                                           daemon=True)
        self._connector.start()

    # --- GUI ----------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False,
                            show_share_button=False)
        self.status_md = gui.add_markdown("**Supervisor:** connecting …")
        self.reconnect_btn = gui.add_button(
            "Reconnect", color="gray", hint="Ask the supervisor again for its info and milestones"
        )
        self.result_md = gui.add_markdown("")
        with gui.add_folder("Plan"):
            self.path_btn = gui.add_button("Find path", color="blue")
            self.cloud_btn = gui.add_button("Show cloud start → goal", color="teal")
            self.cost_dd = gui.add_dropdown("Cost", ["time", "volume", "hops"],
                                            initial_value="time")
            self.algorithm_dd = gui.add_dropdown("Algorithm", ["astar", "report"],
                                                 initial_value="astar")
        with gui.add_folder("Animation"):
            self.playback = gui.add_button_group("Playback", ["Play", "Pause"])
            self.time_slider = gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0)
            self.speed_dd = gui.add_dropdown(
                "Speed", [f"{s:g}x" for s in self.player.settings.speeds], initial_value="1x"
            )
            self.step_md = gui.add_markdown("No animation loaded.")
        with gui.add_folder("Metamodule"):
            self.connection_dd = gui.add_dropdown(
                "Connection", [c.value for c in model.Connection],
                initial_value=model.DEFAULT_CONNECTION.value,
            )
            self.start_dd, self.start_q = self._shape_inputs("Start", self.settings.start_move)
            self.goal_dd, self.goal_q = self._shape_inputs("Goal", self.settings.goal_move)
        with gui.add_folder("Obstacles"):
            self.click_dd = gui.add_dropdown(
                "Click", ["adds a box", "removes a box", "does nothing"],
                initial_value="adds a box",
                hint="Click a box face to stack a box on it, or the floor to put one there. "
                "Shift-click removes.",
            )
            self.preset_dd = gui.add_dropdown(
                "Preset", list(PRESETS), initial_value=self.settings.default_preset
            )
            self.preset_btn = gui.add_button("Apply preset")
            self.clear_btn = gui.add_button("Clear obstacles")
            self.obstacles_md = gui.add_markdown("0 obstacle boxes")
        with gui.add_folder("Program", expand_by_default=False):
            self.program_txt = gui.add_text("Instructions", DEFAULT_PROGRAM, multiline=True)
            self.program_btn = gui.add_button("Run program")
            self.plate_btn = gui.add_button(
                "Plate demo", hint="Report 2.5: lift a plate from the floor with the virtual "
                "connector approach, carry it over and put it down (runs /v1/programs).",
            )
            self.lift_btn = gui.add_button(
                "Cooperative lift", hint="Issue 16: two metamodules pick up a 0.44 m plate, "
                "lift it 20 cm, turn it, carry it and put it down, clouds shown (runs "
                "/v1/lifts).",
            )
        self.walk = WalkPanel(self)  # the "Walk" folder (issue 14)
        # the "Room (live)" folder (issue 15)
        self.fleet = FleetPanel(self.server, self.client, main_scene=lambda: self.scene)

        self.reconnect_btn.on_click(lambda _: self._run(self.reload))
        self.connection_dd.on_update(lambda _: self._run(self._change_connection))
        self.preset_btn.on_click(
            lambda _: self._run(lambda: self._apply_preset(self.preset_dd.value))
        )
        self.clear_btn.on_click(
            lambda _: self._run(lambda: self.set_obstacles(np.zeros((0, 3), dtype=np.int64)))
        )
        self.path_btn.on_click(lambda _: self._run(self.find_path))
        self.cloud_btn.on_click(lambda _: self._run(self.show_cloud))
        self.program_btn.on_click(lambda _: self._run(self.run_program))
        self.plate_btn.on_click(lambda _: self._run(self.plate_demo))
        self.lift_btn.on_click(lambda _: self._run(self.lift_demo))
        self.playback.on_click(
            lambda ev: self.player.play() if ev.target.value == "Play" else self.player.pause()
        )
        self.speed_dd.on_update(lambda _: self._set_speed())
        self.time_slider.on_update(self._on_scrub)
        self.server.scene.on_click()(lambda ev: self._on_click(ev, remove=None))
        self.server.scene.on_click(modifier="shift")(lambda ev: self._on_click(ev, remove=True))

    def _shape_inputs(
        self, label: str, initial: tuple[float, ...]
    ) -> tuple[Any, list[Any]]:
        gui = self.server.gui
        dd = gui.add_dropdown(f"{label} shape", [CUSTOM], initial_value=CUSTOM)
        with gui.add_folder(f"{label} joints (move units)", expand_by_default=False):
            nums = [
                gui.add_number(name, float(v), step=0.25)
                for name, v in zip(model.JOINT_NAMES, initial, strict=True)
            ]
        dd.on_update(lambda ev: self._shape_chosen(ev, dd, nums))
        for n in nums:
            n.on_update(lambda _: self._joints_changed())
        return dd, nums

    # --- connection -----------------------------------------------------------
    def _connect(self) -> None:
        for _ in range(self.settings.connect_retries):
            try:
                self.reload()
                return
            except SupervisorError as exc:
                self._error(str(exc), prefix="Supervisor not reachable yet")
                time.sleep(self.settings.connect_interval_s)
            except Exception as exc:  # a reply the viewer cannot use: show it, stop trying
                self._error(f"{type(exc).__name__}: {exc}", prefix="Cannot use the supervisor")
                self.state.status = "failed"
                return
            if getattr(self, "_closing", False):
                return

    def reload(self) -> None:
        """Ask the supervisor for its info and milestones; (re)build the scene."""
        info = self.client.info()
        grid = self.client.grid()
        self.state.info = info
        self.state.grid = grid
        connections = [str(c) for c in info.get("connections") or []
                       if str(c) in {x.value for x in model.Connection}]
        if connections:
            self.connection_dd.options = connections
            if self.connection_dd.value not in connections:
                self.connection_dd.value = connections[0]  # type: ignore[misc]
        if self.scene is None:
            self.scene = RobotScene(self.server, grid)
            self.scene.add_metamodule(self.connection_dd.value, self.start_rad())
            self.scene.add_metamodule(self.connection_dd.value, self.goal_rad(), opacity=0.25)
            self.scene.frame_camera()
        self._load_milestones()
        self.state.connected = True
        self.state.status = "connected"
        if self.state.last_error is not None and self.state.last_error in self.result_md.content:
            self.result_md.content = ""  # the connection errors are over
        self.state.last_error = None
        self._apply_preset(self.settings.default_preset)
        counts = info.get("counts", {}).get(self.state.connection, {})
        self.status_md.content = (
            f"**Supervisor:** {self.client.base_url} — model `{info.get('model_hash', '?')}`, "
            f"grid {list(grid.shape)} from {list(grid.lo)}, "
            f"{counts.get('milestones', '?')} milestones, {counts.get('edges', '?')} edges"
        )

    def _load_milestones(self) -> None:
        conn = self.connection_dd.value
        self.state.connection = conn
        ms = self.client.milestones(conn)
        self.state.milestones = ms
        names: dict[str, tuple[float, ...]] = {}
        for m in ms:
            key = m.name or f"milestone {m.id}"
            names.setdefault(key, m.q_move)
        self._names = names
        options = [CUSTOM, *sorted(names)]
        for dd, q in ((self.start_dd, self.start_move()), (self.goal_dd, self.goal_move())):
            dd.options = options
            dd.value = self._name_of(q)

    def _name_of(self, q: FloatArray) -> str:
        """Name of the milestone at joints ``q`` (move units), else the custom entry."""
        for m in self.state.milestones:
            if np.allclose(m.q_move, q):
                return m.name or f"milestone {m.id}"
        return CUSTOM

    def _change_connection(self) -> None:
        if self.scene is None:
            return
        self._load_milestones()
        for r, q in ((0, self.start_rad()), (1, self.goal_rad())):
            self.scene.set_pose(r, q, connection=self.connection_dd.value)

    # --- inputs -----------------------------------------------------------
    def start_move(self) -> FloatArray:
        """Start joints (move units), shape (6,)."""
        return np.array([n.value for n in self.start_q], dtype=np.float64)

    def goal_move(self) -> FloatArray:
        """Goal joints (move units), shape (6,)."""
        return np.array([n.value for n in self.goal_q], dtype=np.float64)

    def start_rad(self) -> FloatArray:
        """Start joints (rad), shape (6,)."""
        return model.rad_from_move(self.start_move())

    def goal_rad(self) -> FloatArray:
        """Goal joints (rad), shape (6,)."""
        return model.rad_from_move(self.goal_move())

    def set_shape(self, which: str, q_move: npt.ArrayLike) -> None:
        """Set the start or goal joints (move units), shape (6,)."""
        q = np.asarray(q_move, dtype=np.float64).reshape(6)
        nums = self.start_q if which == "start" else self.goal_q
        for n, v in zip(nums, q, strict=True):
            n.value = float(v)
        self._joints_changed()

    def _shape_chosen(self, event: Any, dd: Any, nums: list[Any]) -> None:
        if event.client is None:  # set by the viewer to name the joints, not chosen
            return
        q = self._names.get(dd.value)
        if q is None:
            return
        for n, v in zip(nums, q, strict=True):
            n.value = float(v)
        self._joints_changed()

    def _joints_changed(self) -> None:
        self.start_dd.value = self._name_of(self.start_move())
        self.goal_dd.value = self._name_of(self.goal_move())
        if self.scene is None:
            return
        if not self.player.playing:
            self.scene.set_pose(0, self.start_rad())
        self.scene.set_pose(1, self.goal_rad())

    # --- obstacles -----------------------------------------------------------
    @property
    def obstacles(self) -> IntArray:
        """The obstacle boxes now drawn, shape (N, 3)."""
        return np.zeros((0, 3), np.int64) if self.scene is None else self.scene.obstacle_boxes

    def set_obstacles(self, boxes: npt.ArrayLike) -> None:
        """Replace the obstacles (boxes (N, 3) inside the grid)."""
        if self.scene is None:
            return
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        if self.state.grid is not None and len(b):
            outside = ~self.state.grid.contains(b)
            if outside.any():
                raise ValueError(f"obstacles: expected boxes inside the grid, got "
                                 f"{b[outside].tolist()[:5]}")
        self.scene.set_obstacles(b)
        self.obstacles_md.content = f"{len(self.scene.obstacle_boxes)} obstacle boxes"

    def _apply_preset(self, name: str) -> None:
        if self.state.grid is not None:
            self.set_obstacles(preset_boxes(name, self.state.grid))

    def _on_click(self, event: Any, remove: bool | None) -> None:
        if self.scene is None or self.state.grid is None:
            return
        mode = self.click_dd.value
        if remove is None:
            if mode == "does nothing":
                return
            remove = mode == "removes a box"
        try:
            self.click_box(event.ray_origin, event.ray_direction, remove)
        except ValueError as exc:
            self._error(str(exc))

    def click_box(
        self, ray_origin: npt.ArrayLike, ray_direction: npt.ArrayLike, remove: bool
    ) -> tuple[int, int, int] | None:
        """Add (or remove) the obstacle box a click ray points at; returns the box changed."""
        if self.scene is None or self.state.grid is None:
            return None
        g = self.state.grid
        occupied = [tuple(int(x) for x in b) for b in self.obstacles.tolist()]
        pick = pick_box(ray_origin, ray_direction, occupied, g.lo, g.hi)  # type: ignore[arg-type]
        if remove:
            if pick.hit is None:
                return None
            keep = [b for b in occupied if b != pick.hit]
            self.set_obstacles(np.array(keep, dtype=np.int64).reshape(-1, 3))
            return pick.hit
        if pick.place is None:
            return None
        self.set_obstacles(np.array([*occupied, pick.place], dtype=np.int64))
        return pick.place

    # --- requests -----------------------------------------------------------
    def _run(self, action: Any) -> None:
        """Run a GUI action; a failure is shown, never swallowed."""
        if not self._busy.acquire(blocking=False):
            self.result_md.content = "*Busy with the previous request …*"
            return
        try:
            self.state.requests += 1
            action()
        except (SupervisorError, ValueError) as exc:
            self._error(str(exc))
        except Exception as exc:  # shown too, then logged by viser
            self._error(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._busy.release()

    def _error(self, message: str, prefix: str = "Error") -> None:
        self.state.last_error = message
        self.result_md.content = f"**{prefix}:** {message}"

    def find_path(self) -> PathReply:
        """``/v1/path`` from the start to the goal among the obstacles; animate it."""
        self.result_md.content = "*Finding a path …*"
        reply = self.client.path(
            self.connection_dd.value, self.start_move(), self.goal_move(), self.obstacles,
            cost=self.cost_dd.value, algorithm=self.algorithm_dd.value,
        )
        self.state.last_error = None
        cost = "—" if reply.cost is None else f"{reply.cost:.3g}"
        self.result_md.content = (
            f"**Path: {reply.status}** — {len(reply.steps)} steps, cost {cost} "
            f"({self.cost_dd.value}), {reply.edges_checked} edges checked, "
            f"{reply.elapsed_ms:.1f} ms"
        )
        if reply.status == "found" and reply.steps:
            if self.scene is not None:
                self.scene.set_cloud(None)
            self._play(timeline_from_path(reply))
        self.state.last_path = reply  # published once the scene and the player have it
        return reply

    def show_cloud(self) -> CloudReply:
        """``/v1/cloud`` of the move start -> goal; draw it and animate the move."""
        reply = self.client.cloud(self.connection_dd.value, self.start_move(), self.goal_move())
        self.state.last_cloud = reply
        self.state.last_error = None
        assert self.scene is not None
        self.scene.set_step_clouds([])
        self.scene.set_cloud(reply.boxes)
        hits = int(self.scene.cloud_colliding.sum())
        sc = reply.self_collision
        self.result_md.content = (
            f"**Cloud** ({reply.source}): {reply.size} boxes, {reply.duration_s:.2f} s, "
            f"{hits} meeting obstacles"
            + (f", self-collision of submodules {sc.get('submodules')}" if sc else "")
        )
        self._play(timeline_from_moves(self.start_rad(), self.goal_rad(), wrap=False,
                                       label="move"))
        return reply

    def run_program(self) -> ProgramReply:
        """``/v1/programs`` of the text area; animate its trajectory and its moves' clouds."""
        reply = self.client.program(self.connection_dd.value, self.program_txt.value,
                                    self.obstacles, q_start_move=self.start_move())
        self.state.last_program = reply
        self.state.last_error = None
        blocked = [m for m in reply.moves if m.get("free") is False]
        lines = [f"**Program:** {len(reply.moves)} moves, {reply.duration_s:.2f} s, "
                 f"{len(blocked)} blocked, {len(reply.issues)} issues"]
        lines += [f"- line {m.get('line')}: `{m.get('instruction', '')}` meets "
                  f"{m.get('colliding_boxes')}" for m in blocked[:5]]
        lines += [f"- line {i.get('line')}: {i.get('kind')}: {i.get('message')}"
                  for i in reply.issues[:5]]
        self.result_md.content = "\n".join(lines)
        if len(reply.times):
            if self.scene is not None:
                self.scene.set_cloud(None)
            self._play(timeline_from_program(reply))
        return reply

    def plate_demo(self) -> ProgramReply:
        """Run the plate demo from the I shape (its text goes into the program box)."""
        demo = plate_demo()
        self.program_txt.value = demo.program  # type: ignore[misc]
        self.set_shape("start", np.zeros(6))
        if demo.obstacles is not None and self.state.grid is not None:
            self.set_obstacles(demo.obstacles[self.state.grid.contains(demo.obstacles)])
        if demo.b_root2world is not None and self.scene is not None:
            if len(self.scene.robots) < 3:
                self.scene.add_metamodule(self.connection_dd.value)
            self.scene.set_pose(2, np.zeros(6), root2world=demo.b_root2world)
        reply = self.run_program()
        self.result_md.content += f"\n\n*Plate demo: {demo.note}.*"
        return reply

    def lift_demo(self) -> LiftReply:
        """``/v1/lifts`` of :func:`lift_demo`: draw the second metamodule and the large plate,
        animate both robots and the plate, and show the clouds chunk by chunk."""
        demo = lift_demo()
        self.result_md.content = "*Planning the cooperative lift …*"
        reply = self.client.lift(demo.body)
        self.state.last_lift = reply
        self.state.last_error = None
        pe = "—" if reply.max_position_error is None else f"{reply.max_position_error * 1e3:.4f}"
        ae = "—" if reply.max_angle_error is None else \
            f"{np.degrees(reply.max_angle_error):.4f}"
        self.result_md.content = (
            f"**Cooperative lift: {reply.status}** — {reply.reason}; "
            f"{len(reply.times)} servo steps, {len(reply.clouds)} cloud chunks, constraint "
            f"error ≤ {pe} mm / {ae}°\n\n`" + " / ".join(reply.program.split("\n")).strip(" /")
            + "`")
        if self.scene is None or not len(reply.times):
            return reply
        self._lift = (demo, reply)
        if self._lift_robot is None or self._lift_robot >= len(self.scene.robots):
            self._lift_robot = self.scene.add_metamodule("SRS")
        self.scene.set_cloud(None)
        self._play(timeline_from_lift(reply, demo.origin))
        return reply

    def _show_lift(self, t: float) -> None:
        assert self.scene is not None and self._lift is not None
        demo, reply = self._lift
        k = int(np.searchsorted(reply.times, t + 1e-9, side="right")) - 1
        k = min(max(k, 0), len(reply.times) - 1)
        shift = demo.room2viewer()
        self.scene.set_pose(0, reply.q[k, 0], backward=False, root2world=shift @ demo.roots[0])
        if self._lift_robot is not None:
            self.scene.set_pose(self._lift_robot, reply.q[k, 1], backward=False,
                                root2world=shift @ demo.roots[1])
        if "lift" not in self.scene.plates:
            self.scene.add_large_plate("lift", demo.plate_size, shift @ reply.plate_poses[k])
        else:
            self.scene.set_plate_pose("lift", shift @ reply.plate_poses[k])

    # --- animation -----------------------------------------------------------
    def _play(self, timeline: Timeline) -> None:
        if self.scene is not None:
            self.scene.set_step_clouds(list(timeline.step_clouds))
            self.scene.clear_plates()
            # the lift's second robot stands in for the goal ghost (robot 1) while it plays
            lifting = timeline.label == "lift"
            if len(self.scene.robots) > 1:
                self.scene.robots[1].frame.visible = not lifting
            if self._lift_robot is not None and self._lift_robot < len(self.scene.robots):
                self.scene.robots[self._lift_robot].frame.visible = lifting
        self.time_slider.max = max(timeline.duration, 0.01)
        self.player.load(timeline, play=True)

    def _on_frame(self, t: float, q: FloatArray, step: int) -> None:
        if self.scene is None:
            return
        tl = self.player.timeline
        if tl is not None and tl.label == "lift" and self._lift is not None:
            self._show_lift(t)
        elif tl is not None and tl.label == "program":
            backward, root2world = tl.root_at(t)
            self.scene.set_pose(0, q, backward=backward,
                                root2world=np.eye(4) if root2world is None else root2world)
            self._show_plates(tl, t)
        else:
            self.scene.set_pose(0, q, backward=False, root2world=np.eye(4))
        if tl is not None and tl.step_clouds:
            self.scene.show_step(step)
        self.time_slider.value = round(t, 2)  # type: ignore[misc]
        n = 0 if tl is None else tl.n_steps
        self.step_md.content = f"{tl.label if tl else ''} step {step + 1}/{n}, t = {t:.2f} s"

    def _show_plates(self, tl: Timeline, t: float) -> None:
        assert self.scene is not None
        for index, (pose, held) in tl.plates_at(t).items():
            name = str(index)
            if name not in self.scene.plates:
                self.scene.add_plate(name, pose)
            if held is not None:
                if self.scene.plates[name].carrier != (0, int(held)):
                    self.scene.attach_plate(name, 0, int(held))
            elif self.scene.plates[name].carrier is not None or not np.allclose(
                    self.scene.plates[name].plate2world, pose):
                self.scene.set_plate_pose(name, pose)

    def _on_scrub(self, event: Any) -> None:
        if event.client is None:  # set by the player, not by a person
            return
        self.player.pause()
        self.player.seek(float(self.time_slider.value))

    def _set_speed(self) -> None:
        self.player.speed = float(self.speed_dd.value.rstrip("x"))

    def close(self) -> None:
        """Stop the player and the connection thread."""
        self._closing = True
        self.player.close()
        self.walk.close()
        self.fleet.close()
        self.client.close()


@dataclass
class ViewerHandle:
    """A running viewer: its address, its app (scene, state) and how to stop it."""

    url: str
    server: viser.ViserServer
    app: ViewerApp

    def stop(self) -> None:
        """Stop the viewer's threads and its web server."""
        self.app.close()
        self.server.stop()


def start_viewer(
    server_url: str, port: int = 8080, host: str = "127.0.0.1",
    settings: ViewerSettings = ViewerSettings(), token: str | None = None,
) -> ViewerHandle:
    """Start the viewer (non-blocking) against the supervisor at ``server_url``."""
    client = SupervisorClient(server_url, timeout_s=settings.request_timeout_s, token=token)
    server = viser.ViserServer(host=host, port=port, label="Roombots", verbose=False)
    app = ViewerApp(server, client, settings)
    url = f"http://{host}:{server.get_port()}"
    return ViewerHandle(url, server, app)
