"""The viewer's live room (issue 15): a "Room (live)" GUI folder over ``/v1/rooms``.

Choose a room of the supervisor and *follow* it: the panel draws the room
(:class:`viewer.room_scene.RoomScene`) and follows ``GET /v1/rooms/{room}/events`` in a
background thread (:class:`viewer.live.EventFollower`). Every event marks the view dirty;
a refresher thread then reads ``GET /v1/rooms/{room}`` once (events that come together are
drawn together) and draws what it says: every metamodule at its foothold with its joints,
a mark in the robot's colour on the site it stands on, every lying plate, every active
reservation as translucent boxes in the colour of its robot, and the robots' states (and
whom they wait for) in a list.

Starting a walk from the GUI: the viewer *drives* only the robots whose tokens it holds
(reporting progress needs the robot's own token): those it created (the fleet demo, "Add
robot"), or one whose token is pasted in the panel. It then plays that robot as a simulated
robot would (:class:`viewer.live.FleetSimulator`: walk, then each step reported done at its
simulated time, the clock accelerated by ``Speed``), and draws the robot moving between two
reports. A robot driven by someone else (its own firmware, a script) is only shown: its
reservation and its steps appear as its events come.

The "Fleet demo" creates the room :func:`fleet_demo` (``PUT``), adds 4 robots on its sites
and sends each across the room at once; the view follows them through the event stream.

Names in the scene tree (the :class:`RoomScene` prefix ``/live``)::

    /live/robots/robot-<id>       a metamodule
    /live/marks/robot-<id>        the site under its held end, in its colour
    /live/boxes/reservation-<id>  the robot's active reservation (translucent)
    /live/boxes/plate-<id>        a lying plate
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from roombots import model
from roombots.model.constants import BOX, FloatArray
from roombots.room import builders
from roombots.room.room import Room
from viewer.client import RoomClient, RoomState, SupervisorClient, SupervisorError
from viewer.live import EventFollower, FleetSimulator, SimSettings, SimulatedRobot, robot_colour
from viewer.room_scene import RoomScene

Pose = tuple[str, tuple[int, ...], FloatArray]
"""(held end, site [7], joints in move units (6,))."""

PLATE_COLOUR = (235, 225, 120)
RESERVATION_OPACITY = 0.3


def _floor_site(i: int, j: int, roll: int = 0) -> tuple[int, ...]:
    return (i, j, 1, 0, 0, -1, roll)


@dataclass(frozen=True)
class FleetDemo:
    """The fleet demo: a room and robots (name, start site [7], goal site [7])."""

    room: Room
    robots: tuple[tuple[str, tuple[int, ...], tuple[int, ...]], ...]


def fleet_demo() -> FleetDemo:
    """A 10 × 14 × 5 room (a floor of grid plates; a walk in it plans in about a second) and
    4 robots sent across the room (7 boxes) at once, the outer two east, the inner two west.
    A walk west ends lying 3 boxes towards +y (the east walks: 1 box), so the lanes are 3 or
    4 boxes apart: no robot's end pose covers another's goal, while their swept boxes spill
    into the neighbouring lanes on the way (some wait for the others' reservations)."""
    room = builders.floor(Room.empty((10, 14, 5), "fleet-demo"))
    robots = (("east-1", _floor_site(1, 1), _floor_site(8, 1)),
              ("west-4", _floor_site(8, 4), _floor_site(1, 4)),
              ("west-8", _floor_site(8, 8), _floor_site(1, 8)),
              ("east-12", _floor_site(1, 12), _floor_site(8, 12)))
    return FleetDemo(room, robots)


def parse_site(text: str) -> tuple[int, ...]:
    """A site typed as 7 integers ``i j k sx sy sz r`` (commas or spaces)."""
    parts = text.replace(",", " ").split()
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        raise ValueError(f"site: expected 7 integers 'i j k sx sy sz r', got {text!r}") from None
    if len(values) != 7:
        raise ValueError(f"site: expected 7 integers 'i j k sx sy sz r', got {text!r}")
    return values


class LiveRoomView:
    """Draws :class:`RoomState` snapshots into a :class:`RoomScene` (only what changed)."""

    def __init__(self, scene: RoomScene) -> None:
        self.scene = scene
        self.version: int | None = None
        self.state: RoomState | None = None
        self._drawn: dict[str, Any] = {}
        self._lock = threading.RLock()

    def needs_room(self, state: RoomState) -> bool:
        """Whether the room itself (its version) must be (re)drawn."""
        return self.version != state.version or self.scene.handle is None

    def apply(self, state: RoomState, poses: dict[int, Pose] | None = None) -> None:
        """Draw ``state``; robots in ``poses`` (id -> pose) are drawn there instead (a
        simulated robot between two reports)."""
        poses = poses or {}
        with self._lock:
            if self.needs_room(state):
                if state.room_json is None:
                    raise ValueError("state: the room must be drawn first: expected the room "
                                     "JSON (include_room=true)")
                self.scene.show(state.room_json)
                self._drawn = {}
                self.version = state.version
            want: dict[str, Any] = {}
            for rb in state.robots:
                name = f"robot-{rb.id}"
                fixed, site, q_any = poses.get(rb.id, (rb.fixed, rb.site,
                                                       np.asarray(rb.q_move)))
                q: FloatArray = np.asarray(q_any, dtype=np.float64).reshape(6)
                key: tuple[Any, ...] = ("robot", fixed, tuple(site),
                                        tuple(np.round(q, 9).tolist()), rb.connection)
                want[name] = key
                if self._drawn.get(name) != key:
                    self.scene.set_robot(name, fixed, site, model.rad_from_move(q),
                                         rb.connection)
                mark = ("mark", tuple(site))
                want[f"mark:{name}"] = mark
                if self._drawn.get(f"mark:{name}") != mark:
                    self.scene.mark_site(name, site, robot_colour(rb.id))
            for res in state.reservations:
                name = f"reservation-{res.robot}"
                key = ("boxes", res.id, _boxes_key(res.boxes))
                want[name] = key
                if self._drawn.get(name) != key:
                    self.scene.show_boxes(name, res.boxes, robot_colour(res.robot),
                                          RESERVATION_OPACITY)
            for p in state.plates:
                if len(p.boxes) == 0:
                    continue
                name = f"plate-{p.id}"
                key = ("boxes", p.id, _boxes_key(p.boxes))
                want[name] = key
                if self._drawn.get(name) != key:
                    self.scene.show_boxes(name, p.boxes, PLATE_COLOUR, None)
            for name in set(self._drawn) - set(want):
                if name.startswith("mark:"):
                    self.scene.unmark(name[5:])
                elif name.startswith("robot-"):
                    self.scene.remove_robot(name)
                else:
                    self.scene.remove_boxes(name)
            self._drawn = want
            self.state = state


def _boxes_key(boxes: npt.ArrayLike) -> tuple[tuple[int, ...], ...]:
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    return tuple(sorted(tuple(int(v) for v in r) for r in b.tolist()))


def robots_markdown(state: RoomState, sims: dict[int, SimulatedRobot]) -> str:
    """The robot list: id, name, state, where it stands, whom it waits for, the
    simulation's status for the robots this viewer drives."""
    if not state.robots:
        return f"Room `{state.room}`: no robots yet."
    reserved = {r.robot: r for r in state.reservations}
    lines = ["| robot | state | held end on site | reservation | driven here |",
             "|---|---|---|---|---|"]
    for rb in state.robots:
        res = reserved.get(rb.id)
        waits = state.waits.get(rb.id)
        st = rb.state + (f" (waits for {', '.join(map(str, waits))})" if waits else "")
        rs = "—" if res is None else f"steps {res.steps[0]}..{res.steps[1]}, {len(res.boxes)} boxes"
        sim = sims.get(rb.id)
        drv = "—" if sim is None else f"{sim.status}, {sim.done_steps} steps done"
        lines.append(f"| {rb.id} {rb.name} | {st} | {rb.fixed} {' '.join(map(str, rb.site))} "
                     f"| {rs} | {drv} |")
    return "\n".join(lines)


class FleetPanel:
    """The "Room (live)" GUI folder of one viser server, a client of one supervisor.

    ``main_scene`` returns the viewer's single-robot scene (or ``None``): the live room is
    drawn beside its grid and its metamodules are hidden while a room is followed."""

    def __init__(self, server: viser.ViserServer, client: SupervisorClient,
                 main_scene: Callable[[], Any] | None = None,
                 settings: SimSettings | None = None) -> None:
        self.server = server
        self.rooms = RoomClient(client)
        self.main_scene = main_scene
        self.settings = SimSettings() if settings is None else settings
        self.scene: RoomScene | None = None
        self.view: LiveRoomView | None = None
        self.room: str | None = None
        self.follower: EventFollower | None = None
        self.tokens: dict[int, str] = {}
        """Robot id -> token: the robots this viewer may drive."""
        self.sims: dict[int, SimulatedRobot] = {}
        self.simulators: list[FleetSimulator] = []
        self.last_error: str | None = None
        self.refreshes = 0
        self._dirty = threading.Event()
        self._stop = threading.Event()
        self._refresher: threading.Thread | None = None
        self._busy = threading.Lock()
        self._build_gui()

    # --- GUI ----------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Room (live)", expand_by_default=False):
            self.room_txt = gui.add_text("Room id", "demo")
            self.follow_btn = gui.add_button(
                "Follow room", hint="Draw the room of the supervisor and follow its events")
            self.status_md = gui.add_markdown("Not following a room.")
            self.robots_md = gui.add_markdown("")
            self.robot_dd = gui.add_dropdown("Robot", ["(none)"], initial_value="(none)")
            self.goal_txt = gui.add_text("Goal site", "8 1 1 0 0 -1 0",
                                         hint="i j k sx sy sz r, or click a site")
            self.pick_cb = gui.add_checkbox("Click picks the goal site", False)
            self.token_txt = gui.add_text(
                "Robot token", "", hint="the token of a robot this viewer did not create, to "
                "drive it (else it is only shown)")
            self.walk_btn = gui.add_button("Walk robot to goal", color="blue")
            self.add_btn = gui.add_button("Add robot at goal site", color="gray")
            self.speed_dd = gui.add_dropdown("Speed", ["1x", "2x", "4x", "8x", "16x"],
                                             initial_value=f"{self.settings.speed:g}x"
                                             if f"{self.settings.speed:g}x" in
                                             ("1x", "2x", "4x", "8x", "16x") else "4x")
            self.demo_btn = gui.add_button(
                "Fleet demo", color="teal", hint="Create room 'fleet-demo' (10 × 14 × 5), add "
                "4 robots and send them across the room at once, simulated")
            self.result_md = gui.add_markdown("")
        self.follow_btn.on_click(lambda _: self._run(lambda: self.follow(self.room_txt.value)))
        self.walk_btn.on_click(lambda _: self._run(self._walk_from_gui))
        self.add_btn.on_click(lambda _: self._run(self._add_from_gui))
        self.demo_btn.on_click(lambda _: self._run(lambda: self.run_demo()))
        self.server.scene.on_click()(self._on_click)

    def _run(self, action: Callable[[], Any]) -> None:
        if not self._busy.acquire(blocking=False):
            self.result_md.content = "*Busy with the previous request …*"
            return
        try:
            action()
        except (SupervisorError, ValueError) as exc:
            self._error(str(exc))
        except Exception as exc:
            self._error(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._busy.release()

    def _error(self, message: str) -> None:
        self.last_error = message
        self.result_md.content = f"**Error:** {message}"

    def _speed(self) -> float:
        return float(str(self.speed_dd.value).rstrip("x"))

    def _on_click(self, event: Any) -> None:
        if not self.pick_cb.value or self.scene is None:
            return
        try:
            site = self.scene.pick_site(event.ray_origin, event.ray_direction)
        except ValueError as exc:
            self._error(str(exc))
            return
        if site is None:
            self.result_md.content = "*No site there (click a plate's face next to a free box).*"
            return
        self.goal_txt.value = " ".join(str(v) for v in (*site, 0))  # type: ignore[misc]
        self.scene.mark_site("goal", (*site, 0), (225, 40, 40))

    # --- following ----------------------------------------------------------------------
    def follow(self, room: str) -> RoomState:
        """Draw ``room`` and follow its events (stops following the previous one)."""
        room = room.strip()
        if not room:
            raise ValueError("room: expected a room id, got an empty text")
        state = self.rooms.state(room, include_room=True)  # a 404 before anything changes
        self.unfollow()
        if self.scene is not None:
            self.scene.clear()
        self.scene = RoomScene(self.server, prefix="/live", origin=self._origin(state.shape))
        self.view = LiveRoomView(self.scene)
        self.room = room
        self._apply(state)
        self.frame_camera()
        self._show_main(False)
        self._stop.clear()
        self.follower = EventFollower(self.rooms, room, self._on_event,
                                      after=state.last_event, on_error=self._error).start()
        self._refresher = threading.Thread(target=self._refresh_loop, name="live-refresh",
                                           daemon=True)
        self._refresher.start()
        return state

    def frame_camera(self, shift: float = 0.3) -> None:
        """Look at the followed room from the front right, for new browsers and the
        connected ones; the room is drawn ``shift`` × its diagonal left of the picture's
        centre (the GUI panel covers the right of the page)."""
        if self.scene is None or self.scene.handle is None:
            return
        size = np.asarray(self.scene.handle.room.shape, dtype=np.float64) * BOX
        centre = self.scene.origin + 0.5 * size - 0.5 * BOX
        centre[2] = self.scene.origin[2] + 0.2 * size[2]
        span = float(np.linalg.norm(size))
        back = np.array([0.45, -0.85, 0.8]) / np.linalg.norm([0.45, -0.85, 0.8])
        right = np.cross(-back, np.array([0.0, 0.0, 1.0]))
        right /= np.linalg.norm(right)
        look = centre + shift * span * right
        pos = look + 1.05 * span * back
        cam = self.server.initial_camera
        cam.position = tuple(pos)
        cam.look_at = tuple(look)
        cam.up = (0.0, 0.0, 1.0)
        for client in self.server.get_clients().values():
            # a client's position moves its look_at too: the position first, then look_at
            client.camera.position = tuple(pos)
            client.camera.look_at = tuple(look)
            client.camera.up_direction = (0.0, 0.0, 1.0)

    def unfollow(self) -> None:
        """Stop following (the drawing stays)."""
        self._stop.set()
        if self.follower is not None:
            self.follower.stop()
            self.follower = None
        if self._refresher is not None and self._refresher is not threading.current_thread():
            self._refresher.join(timeout=5.0)
        self._refresher = None

    def _origin(self, shape: tuple[int, int, int]) -> tuple[float, float, float]:
        """Where the room is drawn: beside the single-robot scene's grid on its -x side (2
        boxes apart; the Walk folder's room is on its +x side), else at the origin."""
        ms = self.main_scene() if self.main_scene is not None else None
        grid = getattr(ms, "grid", None)
        if grid is None:
            return (0.0, 0.0, 0.0)
        return (float(grid.lo[0] - 2 - shape[0]) * BOX, 0.0, 0.0)

    def _show_main(self, visible: bool) -> None:
        ms = self.main_scene() if self.main_scene is not None else None
        for rb in getattr(ms, "robots", []):
            rb.frame.visible = visible

    def _on_event(self, _event: Any) -> None:
        self._dirty.set()

    def _refresh_loop(self) -> None:
        while not self._stop.is_set():
            dirty = self._dirty.wait(0.05)
            if self._stop.is_set():
                return
            try:
                if dirty:
                    self._dirty.clear()
                    self.refresh()
                elif self.view is not None and self.view.state is not None and any(
                        s.running for s in self.simulators):
                    self.view.apply(self.view.state, self._poses())
            except (SupervisorError, ValueError) as exc:
                self._error(str(exc))

    def _poses(self) -> dict[int, Pose]:
        out: dict[int, Pose] = {}
        for sim in self.simulators:
            out.update(sim.poses())
        return out

    def refresh(self) -> RoomState:
        """Read the room's state now and draw it."""
        if self.room is None or self.view is None:
            raise ValueError("refresh: no room followed yet (Follow room first)")
        state = self.rooms.state(self.room, include_room=False)
        if self.view.needs_room(state):
            state = self.rooms.state(self.room, include_room=True)
        self._apply(state)
        return state

    def _apply(self, state: RoomState) -> None:
        assert self.view is not None
        self.view.apply(state, self._poses())
        self.refreshes += 1
        n_res = len(state.reservations)
        self.status_md.content = (
            f"**Room `{state.room}`** (version {state.version}, {list(state.shape)}): "
            f"{len(state.robots)} robots, {len(state.plates)} plates, {n_res} reservations; "
            f"event {state.last_event}")
        self.robots_md.content = robots_markdown(state, self.sims)
        options = [f"{r.id} {r.name}" for r in state.robots] or ["(none)"]
        if list(self.robot_dd.options) != options:
            keep = self.robot_dd.value
            self.robot_dd.options = options
            if keep in options:
                self.robot_dd.value = keep  # type: ignore[misc]

    # --- driving robots -----------------------------------------------------------------
    def add_robot(self, name: str, site: tuple[int, ...], fixed: str = "C0X",
                  q_move: npt.ArrayLike | None = None) -> int:
        """Add a robot to the followed room (admin); the viewer keeps its token."""
        if self.room is None:
            raise ValueError("add robot: follow a room first")
        rid, token = self.rooms.add_robot(self.room, name, site, fixed, q_move)
        self.tokens[rid] = token
        return rid

    def walk(self, robot: int, goal: tuple[int, ...], token: str | None = None
             ) -> SimulatedRobot:
        """Send ``robot`` to ``goal`` [7] and play it as a simulated robot (its token: the
        one the viewer holds, or ``token``)."""
        if self.room is None:
            raise ValueError("walk: follow a room first")
        tok = token or self.tokens.get(robot)
        if not tok:
            raise ValueError(f"walk: robot {robot} is not driven by this viewer (no token): "
                             "its plan and reservation are shown as its events come; paste "
                             "its token to drive it")
        if robot in self.sims and self.sims[robot].status in ("planning", "moving", "waiting"):
            raise ValueError(f"walk: robot {robot} is already walking "
                             f"({self.sims[robot].status})")
        self.tokens[robot] = tok
        sim = SimulatedRobot(robot, tok, tuple(int(v) for v in goal))
        self.sims[robot] = sim
        self._start([sim])
        return sim

    def _start(self, robots: list[SimulatedRobot]) -> FleetSimulator:
        assert self.room is not None
        s = SimSettings(speed=self._speed(), horizon=self.settings.horizon,
                        retry_s=self.settings.retry_s, max_attempts=self.settings.max_attempts)
        sim = FleetSimulator(self.rooms, self.room, robots, s).start()
        self.simulators = [x for x in self.simulators if x.running] + [sim]
        return sim

    def _selected_robot(self) -> int:
        v = str(self.robot_dd.value)
        if not v or not v.split()[0].isdigit():
            raise ValueError("robot: choose a robot of the room first")
        return int(v.split()[0])

    def _walk_from_gui(self) -> None:
        robot = self._selected_robot()
        goal = parse_site(self.goal_txt.value)
        self.walk(robot, goal, self.token_txt.value.strip() or None)
        self.result_md.content = f"Robot {robot} walks to {' '.join(map(str, goal))}."

    def _add_from_gui(self) -> None:
        site = parse_site(self.goal_txt.value)
        rid = self.add_robot(f"robot-{len(self.tokens) + 1}", site)
        self.result_md.content = f"Robot {rid} added on {' '.join(map(str, site))}."

    def run_demo(self, room: str = "fleet-demo", speed: float | None = None
                 ) -> FleetSimulator:
        """The fleet demo: create ``room`` (:func:`fleet_demo`), follow it, add its 4
        robots and send them all across the room at once (simulated, ``speed`` x)."""
        if speed is not None:
            label = f"{speed:g}x"
            if label not in self.speed_dd.options:
                self.speed_dd.options = [*self.speed_dd.options, label]
            self.speed_dd.value = label  # type: ignore[misc]
        demo = fleet_demo()
        self.stop_simulation()
        room = self._fresh_room(room)
        self.rooms.put_room(room, demo.room.to_json(bits=True))
        self.room_txt.value = room  # type: ignore[misc]
        self.follow(room)
        robots = []
        for name, start, goal in demo.robots:
            rid = self.add_robot(name, start)
            robots.append(SimulatedRobot(rid, self.tokens[rid], goal, name))
        for rb in robots:
            self.sims[rb.id] = rb
        sim = self._start(robots)
        self.result_md.content = (f"Fleet demo: {len(robots)} robots in room `{room}` "
                                  f"walking across it at {self._speed():g}x.")
        return sim

    def _fresh_room(self, room: str) -> str:
        """``room``, or ``room-2``, ``room-3``, ... the first without robots (robots stay in
        a room: the demo starts in an empty one)."""
        for n in range(1, 1000):
            name = room if n == 1 else f"{room}-{n}"
            try:
                if not self.rooms.state(name).robots:
                    return name
            except SupervisorError as exc:
                if exc.status_code == 404:
                    return name
                raise
        raise ValueError(f"room: no free name {room}-N for the demo (N < 1000)")

    def stop_simulation(self) -> None:
        """Stop driving the simulated robots."""
        for sim in self.simulators:
            sim.stop()
        self.simulators = []

    def close(self) -> None:
        """Stop the simulated robots, the event stream and the refresher."""
        self.stop_simulation()
        self.unfollow()
