"""The "Walk" folder of the viewer (issue 14): load a room, pick a start foothold and a goal
site, plan a walk with ``POST /v1/walk`` and play it in the room.

The room (a preset of :mod:`roombots.room.builders`, a room JSON file, or JSON text) is drawn
by :class:`viewer.room_scene.RoomScene` beside the single-robot grid (room box (0, 0, 0) at
``origin``, the room's floor k = 0 on the viewer's floor plane). A click on a site face picks
the start site (the held end ``C0X``/``C3X`` and the roll come from the folder) or the goal
site (any roll, or the roll chosen). The walk is played by its own :class:`Player`: every move
under the servo law with the robot drawn from its current foothold, each lock and unlock
``LOCK_S`` long (the connector disc turns green half-way through a lock; half-way through an
unlock it turns red and the foothold changes: the other end, locked on its site, becomes the
root), the current move's cloud drawn in the room (the past ones, and the last one during a
lock or unlock, faint). While a room is shown the single-robot scene's metamodules and
obstacle boxes are hidden ("Close room" shows them again). Failures are shown in
the viewer's status panel like the rest of the GUI.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, LOCK_S, FloatArray, IntArray
from roombots.room import builders
from roombots.room.footholds import Fixed, check_site_in
from roombots.room.room import Room
from viewer.animation import Player, Timeline, timeline_from_moves
from viewer.client import WalkReply
from viewer.room_scene import RoomScene, RoomSceneSettings, as_room


class WalkHost(Protocol):
    """What the Walk folder uses of the app that hosts it (:class:`viewer.app.ViewerApp`),
    named here so that the panel does not import the app (no import circle)."""

    server: Any
    state: Any
    client: Any
    scene: Any
    click_dd: Any
    connection_dd: Any
    result_md: Any

    def _run(self, action: Any) -> None: ...

    def _error(self, message: str, prefix: str = "Error") -> None: ...

FROM_TEXT = "(room file or JSON below)"
CLICK_MODES = ("picks the start site", "picks the goal site", "does nothing")
WALKER = "walker"
CLOUD_COLOUR = (60, 190, 110)
CLOUD_OPACITY = 0.35
PAST_CLOUD_OPACITY = 0.1

PRESET_WALKS: dict[str, tuple[tuple[int, ...], tuple[float, ...], tuple[int, ...]]] = {
    "bridge-8x6x4": ((1, 2, 1, 0, 0, -1, 0), (0, 0, 1, 1, 0, 0), (6, 2, 1, 0, 0, -1)),
    "wall-5x5x4": ((3, 2, 1, 0, 0, -1, 0), (0, 0, 1, 1, 0, 0), (1, 2, 3, -1, 0, 0)),
    "furniture-8x8x4": ((1, 1, 1, 0, 0, -1, 0), (0, 0, 1, 1, 0, 0), (1, 5, 2, 0, 0, -1)),
    "furniture-10x10x10": ((3, 4, 1, 0, 0, -1, 0), (0, 0, 1, 1, 0, 0), (3, 1, 3, 0, 0, -1)),
}
"""A start site [7], start joints (move units, C0X held) and a goal site [6] per preset: over
the gap, up the wall, onto the step."""


@dataclass(frozen=True)
class WalkState:
    """What is held at one instant of a walk: the foothold (the root) and the locked ends."""

    fixed: Fixed
    site: tuple[int, ...]
    locked: frozenset[str]


@dataclass(frozen=True)
class WalkAnimation:
    """A walk as a :class:`Timeline` (one timeline step per walk step) and the state of each.

    Attributes:
        timeline: joints (rad) over time; ``step`` is the index of the walk step.
        before / after: the state at the start and the end of each step, length S.
        switch_s: when each step's state changes (the middle of a lock or unlock; a move's
            start), shape (S,).
        clouds: each step's room boxes (empty for locks and unlocks).
        move_of_step: the last move at or before each step (-1 before the first), shape (S,).
    """

    timeline: Timeline
    before: tuple[WalkState, ...]
    after: tuple[WalkState, ...]
    switch_s: FloatArray
    clouds: tuple[IntArray, ...]
    move_of_step: IntArray

    def state_at(self, t: float) -> WalkState:
        """The foothold and the locked ends at time ``t`` (s)."""
        s = self.timeline.step_at(t)
        if s < 0:
            return self.before[0]
        return self.after[s] if t >= self.switch_s[s] else self.before[s]


def walk_animation(reply: WalkReply, start_fixed: Fixed | str, start_site: npt.ArrayLike,
                   q_start: npt.ArrayLike) -> WalkAnimation:
    """The animation of a found walk starting held at ``start_fixed`` on ``start_site`` [7]
    at joints ``q_start`` (rad), shape (6,) (a walk may begin with a lock: the free end
    already on a site).

    ``ValueError`` when the steps do not chain (a move from another foothold than the one
    the previous steps leave, an unlock of an end that is not locked, ...)."""
    if not reply.steps:
        raise ValueError(f"walk: expected steps, got none (status {reply.status})")
    fixed = Fixed.parse(start_fixed)
    site = tuple(int(v) for v in np.asarray(start_site).reshape(-1))
    state = WalkState(fixed, site, frozenset((fixed.value,)))
    lock_sites: dict[str, tuple[int, ...]] = {fixed.value: site}
    q_now = np.asarray(q_start, dtype=np.float64).reshape(6)
    times: list[FloatArray] = [np.zeros(1)]
    qs: list[FloatArray] = [q_now[None]]
    steps: list[IntArray] = [np.zeros(1, dtype=np.int64)]
    starts, switch, before, after, clouds, move_of = [], [], [], [], [], []
    t0, last_move = 0.0, -1
    for s, st in enumerate(reply.steps):
        starts.append(t0)
        before.append(state)
        if st.kind == "move":
            if st.fixed != state.fixed.value or (st.site is not None
                                                  and tuple(st.site) != state.site):
                raise ValueError(f"walk: steps[{s}] moves held at {st.fixed} on {st.site}, "
                                 f"expected {state.fixed.value} on {list(state.site)}")
            q = model.rad_from_move(st.path)
            if not np.allclose(model.wrap_angle(q[0] - q_now), 0.0, atol=1e-6):
                raise ValueError(f"walk: steps[{s}] starts at {st.path[0].tolist()} (move), "
                                 "not at the joints the previous steps leave")
            if len(q) > 1:
                tl = timeline_from_moves(q[:-1], q[1:], wrap=True, label="walk")
                times.append(tl.times[1:] + t0)
                qs.append(tl.q[1:])
                steps.append(np.full(len(tl.times) - 1, s, dtype=np.int64))
                q_now = tl.q[-1]
                t0 += tl.duration
            switch.append(starts[-1])
            clouds.append(st.cloud)
            last_move = s
        else:
            conn = str(st.connector)
            if conn not in ("C0X", "C3X"):
                raise ValueError(f"walk: steps[{s}].connector: expected C0X or C3X, got {conn}")
            if st.kind == "lock":
                if st.site is None or conn in state.locked:
                    raise ValueError(f"walk: steps[{s}] locks {conn}, already locked or no site")
                lock_sites[conn] = tuple(st.site)
                state = WalkState(state.fixed, state.site, state.locked | {conn})
            else:
                if conn not in state.locked or len(state.locked) < 2:
                    raise ValueError(f"walk: steps[{s}] unlocks {conn} while the other end is "
                                     "not locked")
                other = Fixed.parse(conn).other
                state = WalkState(other, lock_sites[other.value], state.locked - {conn})
            times.append(np.array([t0 + LOCK_S]))
            qs.append(q_now[None])
            steps.append(np.array([s], dtype=np.int64))
            switch.append(t0 + 0.5 * LOCK_S)
            clouds.append(np.zeros((0, 3), dtype=np.int64))
            t0 += LOCK_S
        after.append(state)
        move_of.append(last_move)
    timeline = Timeline(np.concatenate(times), np.concatenate(qs), np.concatenate(steps),
                        np.asarray(starts, dtype=np.float64), tuple(clouds), label="walk")
    return WalkAnimation(timeline, tuple(before), tuple(after),
                         np.asarray(switch, dtype=np.float64), tuple(clouds),
                         np.asarray(move_of, dtype=np.int64))


def read_room(text: str) -> Room:
    """A room from JSON text or from the path of a room JSON file (``ValueError`` saying
    what was expected)."""
    t = text.strip()
    if not t:
        raise ValueError("room: expected a room JSON file path or JSON text, got nothing")
    if not t.startswith("{"):
        p = Path(t).expanduser()
        if not p.is_file():
            raise ValueError(f"room: expected a room JSON file or JSON text, got {t!r} (no "
                             "such file)")
        t = p.read_text()
    try:
        data = json.loads(t)
    except json.JSONDecodeError as exc:
        raise ValueError(f"room: expected JSON, got an error at line {exc.lineno} column "
                         f"{exc.colno}: {exc.msg}") from None
    return as_room(data)


def parse_joints(text: str, name: str = "start joints") -> FloatArray:
    """Six joint values (move units) from text like ``0 0 1 1 0 0`` (commas allowed)."""
    parts = text.replace(",", " ").split()
    try:
        q = np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{name}: expected 6 numbers (move units), got {text!r}") from None
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name}: expected 6 finite numbers (move units), got {text!r}")
    return q


class WalkPanel:
    """The "Walk" GUI folder of one :class:`viewer.app.ViewerApp` and its room scene."""

    def __init__(self, app: WalkHost, origin: npt.ArrayLike | None = None) -> None:
        self.app = app
        self.server = app.server
        g = app.state.grid
        if origin is None:  # beside the default single-robot grid (x up to 4 boxes)
            hi_x = 4 if g is None else g.hi[0]
            origin = ((hi_x + 3) * BOX, -2 * BOX, 0.0)
        self.room_scene = RoomScene(self.server, "/walk_room", origin, RoomSceneSettings())
        self.start_site: tuple[int, ...] | None = None
        self.goal_site: tuple[int, ...] | None = None
        self.last_walk: WalkReply | None = None
        self.animation: WalkAnimation | None = None
        self._reply: WalkReply | None = None
        self.walks_planned = 0
        self.player = Player(self._on_frame)
        self._cloud_handles: dict[int, Any] = {}
        self._build_gui()
        self.server.scene.on_click()(self._on_click)

    # --- GUI ----------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Walk", expand_by_default=False):
            self.room_dd = gui.add_dropdown("Room", [*builders.PRESETS, FROM_TEXT],
                                            initial_value="bridge-8x6x4")
            self.room_txt = gui.add_text("Room file or JSON", "", hint="A path to a room "
                                         "JSON file (docs/room.md) or the JSON itself")
            self.load_btn = gui.add_button("Load room", color="teal")
            self.room_md = gui.add_markdown("No room loaded.")
            self.click_dd = gui.add_dropdown("Click", list(CLICK_MODES),
                                             initial_value=CLICK_MODES[0])
            self.fixed_dd = gui.add_dropdown("Start end held", ["C0X", "C3X"],
                                             initial_value="C0X")
            self.roll_dd = gui.add_dropdown("Start roll", ["0", "1", "2", "3"],
                                            initial_value="0")
            self.q_txt = gui.add_text("Start joints (move units)", "0 0 1 1 0 0")
            self.goal_fixed_dd = gui.add_dropdown("Goal end", ["either", "C0X", "C3X"],
                                                  initial_value="either")
            self.goal_roll_dd = gui.add_dropdown("Goal roll", ["any", "0", "1", "2", "3"],
                                                 initial_value="any")
            self.max_ms = gui.add_number("Time limit (ms)", 30_000.0, min=1.0, max=30_000.0,
                                         step=1000.0, hint="The planner's max_ms")
            self.sites_md = gui.add_markdown("Start: —  \nGoal: —")
            self.plan_btn = gui.add_button("Plan walk", color="blue")
            self.playback = gui.add_button_group("Walk playback", ["Play", "Pause"])
            self.time_slider = gui.add_slider("Walk time (s)", 0.0, 1.0, 0.01, 0.0)
            self.step_md = gui.add_markdown("No walk loaded.")
            self.close_btn = gui.add_button("Close room", color="gray",
                                            hint="Back to the single-robot scene")
        run = self.app._run
        self.load_btn.on_click(lambda _: run(self.load_selected))
        self.plan_btn.on_click(lambda _: run(self.plan))
        for handle in (self.fixed_dd, self.roll_dd, self.q_txt, self.goal_roll_dd):
            # a value set by the panel itself (event.client None) is drawn by the panel
            handle.on_update(lambda ev: None if ev.client is None else run(self._start_changed))
        self.playback.on_click(
            lambda ev: self.player.play() if ev.target.value == "Play" else self.player.pause())
        self.time_slider.on_update(self._on_scrub)
        self.close_btn.on_click(lambda _: run(self.close_room))

    # --- the room -----------------------------------------------------------------------
    @property
    def room(self) -> Room | None:
        """The room loaded, or ``None``."""
        return self.room_scene.room

    def load_selected(self) -> Room:
        """Load the room the dropdown names (a preset, or the file/JSON in the text box)."""
        name = str(self.room_dd.value)
        if name == FROM_TEXT:
            return self.load_room(read_room(str(self.room_txt.value)))
        return self.load_preset(name)

    def load_preset(self, name: str) -> Room:
        """Load preset ``name`` with its example start and goal when it has one."""
        room = self.load_room(builders.preset(name))
        example = PRESET_WALKS.get(name)
        if example is not None:
            site, q, goal = example
            self.fixed_dd.value = "C0X"  # type: ignore[misc]
            self.roll_dd.value = str(site[6])  # type: ignore[misc]
            self.q_txt.value = " ".join(f"{v:g}" for v in q)  # type: ignore[misc]
            self.set_start(site[:6])
            self.set_goal(goal)
        return room

    def load_room(self, room: Room | dict[str, Any]) -> Room:
        """Draw ``room`` (a :class:`Room` or its JSON) and forget the sites and the walk."""
        self.player.pause()
        self._clear_walk()
        self.start_site = self.goal_site = None
        handle = self.room_scene.show(room)
        r = handle.room
        self.room_scene.frame_camera(clients=True)
        self._show_single_robot(False)
        # clicks now pick sites, not obstacle boxes of the single-robot grid
        self.app.click_dd.value = "does nothing"  # type: ignore[misc]
        self.click_dd.value = CLICK_MODES[0]  # type: ignore[misc]
        d = r.describe()
        self.room_md.content = (f"**{r.name or 'room'}** {r.shape[0]} × {r.shape[1]} × "
                                f"{r.shape[2]}: {d.get('solid', len(r.solid_boxes()))} solid "
                                f"boxes, {len(handle.sites)} sites")
        self._show_sites()
        self.app.result_md.content = f"*Room {r.name or ''} loaded: click a site to start.*"
        return r

    def close_room(self) -> None:
        """Remove the room and its walk; show the single-robot scene again."""
        self.player.pause()
        self._clear_walk()
        self.room_scene.clear()
        self.start_site = self.goal_site = None
        self._reply = None
        self.room_md.content = "No room loaded."
        self.step_md.content = "No walk loaded."
        self._show_sites()
        self._show_single_robot(True)
        if self.app.scene is not None:
            self.app.scene.frame_camera()
        self.app.click_dd.value = "adds a box"  # type: ignore[misc]

    def _show_single_robot(self, visible: bool) -> None:
        """Show or hide the single-robot scene's metamodules (the start and the goal ghost)
        while a room is shown."""
        scene = self.app.scene
        if scene is None:
            return
        for rb in scene.robots[:2]:
            rb.frame.visible = visible
        obstacles = getattr(scene, "_obstacle_handle", None)  # the grid's obstacle boxes
        if obstacles is not None:
            obstacles.visible = visible

    # --- start and goal -----------------------------------------------------------------
    def start_fixed(self) -> Fixed:
        return Fixed.parse(str(self.fixed_dd.value), "start end held")

    def start_site7(self) -> tuple[int, ...] | None:
        """The start site with the chosen roll (7 numbers), or ``None``."""
        if self.start_site is None:
            return None
        return (*self.start_site[:6], int(self.roll_dd.value))

    def start_q_move(self) -> FloatArray:
        return parse_joints(str(self.q_txt.value))

    def set_start(self, site: npt.ArrayLike) -> tuple[int, ...]:
        """Start on ``site`` (6 numbers; 7 sets the roll too), a site of the room."""
        room = self._need_room()
        s = tuple(int(v) for v in np.asarray(site).reshape(-1))
        if len(s) == 7:
            self.roll_dd.value = str(s[6] % 4)  # type: ignore[misc]
        s6 = check_site_in(room, s[:6], "start.site", roll=False)
        self.start_site = tuple(s6)
        self._clear_walk()
        self._start_changed()
        return self.start_site

    def set_goal(self, site: npt.ArrayLike) -> tuple[int, ...]:
        """Aim at ``site`` (6 numbers; 7 sets the goal roll), a site of the room."""
        room = self._need_room()
        s = tuple(int(v) for v in np.asarray(site).reshape(-1))
        if len(s) == 7:
            self.goal_roll_dd.value = str(s[6] % 4)  # type: ignore[misc]
        self.goal_site = tuple(check_site_in(room, s[:6], "goal.site", roll=False))
        self._show_sites()
        return self.goal_site

    def goal_site_request(self) -> tuple[int, ...] | None:
        """The goal site as sent: 6 numbers (any roll) or 7."""
        if self.goal_site is None:
            return None
        roll = str(self.goal_roll_dd.value)
        return self.goal_site if roll == "any" else (*self.goal_site, int(roll))

    def _start_changed(self) -> None:
        """Draw the robot at the start foothold (before any walk is played)."""
        self._show_sites()
        site = self.start_site7()
        if site is None or self.room is None:
            return
        self.player.pause()
        self._clear_walk()
        q = model.rad_from_move(self.start_q_move())
        self.room_scene.set_robot(WALKER, self.start_fixed(), site, q,
                                  connection=str(self.app.connection_dd.value))

    def _show_sites(self) -> None:
        st = self.room_scene.settings
        if self.start_site is not None:
            self.room_scene.mark_site("start", self.start_site, st.start_colour)
        else:
            self.room_scene.unmark("start")
        if self.goal_site is not None:
            self.room_scene.mark_site("goal", self.goal_site, st.goal_colour)
        else:
            self.room_scene.unmark("goal")
        start = "—" if self.start_site7() is None else \
            f"`{self.fixed_dd.value}` on `site {' '.join(map(str, self.start_site7() or ()))}`"
        goal_req = self.goal_site_request()
        goal = "—" if goal_req is None else f"`site {' '.join(map(str, goal_req))}`"
        self.sites_md.content = f"Start: {start}  \nGoal: {goal}"

    def pick(self, ray_origin: npt.ArrayLike, ray_direction: npt.ArrayLike,
             mode: str | None = None) -> tuple[int, ...] | None:
        """Pick the start or goal site (``mode``: one of ``CLICK_MODES``, default the
        folder's) a click ray points at; returns the site (6 numbers) or ``None``."""
        m = str(self.click_dd.value) if mode is None else mode
        if m not in CLICK_MODES:
            raise ValueError(f"click mode: expected one of {list(CLICK_MODES)}, got {m!r}")
        if self.room is None or m == CLICK_MODES[2]:
            return None
        site = self.room_scene.pick_site(ray_origin, ray_direction)
        if site is None:
            self.app.result_md.content = "*No site there: click a site face (dark square).*"
            return None
        if m == CLICK_MODES[0]:
            self.set_start(site)
            self.click_dd.value = CLICK_MODES[1]  # type: ignore[misc]
            self.app.result_md.content = f"*Start site {list(site)}: now click the goal site.*"
        else:
            self.set_goal(site)
            self.app.result_md.content = f"*Goal site {list(site)}: press Plan walk.*"
        return site

    def _on_click(self, event: Any) -> None:
        if self.room is None:
            return
        try:
            self.pick(event.ray_origin, event.ray_direction)
        except ValueError as exc:
            self.app._error(str(exc))

    # --- planning -----------------------------------------------------------------------
    def plan(self) -> WalkReply:
        """``POST /v1/walk`` from the start foothold to the goal site; play a found walk."""
        room = self._need_room()
        start = self.start_site7()
        goal = self.goal_site_request()
        if start is None:
            raise ValueError("start.site: expected a start site (click one in the room), got "
                             "none")
        if goal is None:
            raise ValueError("goal.site: expected a goal site (click one in the room), got none")
        goal_fixed = None if self.goal_fixed_dd.value == "either" else str(
            self.goal_fixed_dd.value)
        self.app.result_md.content = "*Planning the walk …*"
        reply = self.app.client.walk(
            str(self.app.connection_dd.value), room.to_json(bits=True),
            self.start_fixed().value, start, self.start_q_move(), goal, goal_fixed,
            max_ms=float(self.max_ms.value))
        self.walks_planned += 1
        self.app.state.last_error = None
        n_moves = sum(1 for s in reply.steps if s.kind == "move")
        line = (f"**Walk: {reply.status}**" + (f" — {reply.reason}" if reply.reason else "")
                + f"\n\n{n_moves} moves, {reply.locks} locks, {reply.unlocks} unlocks, "
                f"{reply.duration_s:.2f} s; {reply.footholds_expanded} footholds expanded, "
                f"{reply.clouds_checked} clouds checked, {reply.elapsed_ms:.0f} ms"
                + (", verified" if reply.verified else "")
                + (", optimal" if reply.optimal else ""))
        self.app.result_md.content = line
        if reply.status == "found" and reply.steps:
            self.play(reply, self.start_fixed(), start,
                      model.rad_from_move(self.start_q_move()))
        self.last_walk = reply  # published once the scene and the player have it
        return reply

    def play(self, reply: WalkReply, start_fixed: Fixed, start_site: tuple[int, ...],
             q_start: npt.ArrayLike) -> None:
        """Load the walk from ``q_start`` (rad) into the player (its clouds into the room)
        and play it."""
        anim = walk_animation(reply, start_fixed, start_site, q_start)
        self.player.pause()
        self._clear_walk()
        for s, cloud in enumerate(anim.clouds):
            if len(cloud):
                h = self.room_scene.show_boxes(f"walk{s}", cloud, CLOUD_COLOUR, CLOUD_OPACITY)
                h.visible = False
                self._cloud_handles[s] = h
        self.animation, self._reply = anim, reply
        self.time_slider.max = max(anim.timeline.duration, 0.01)
        self.player.load(anim.timeline, play=True)

    # --- animation ----------------------------------------------------------------------
    def _on_frame(self, t: float, q: FloatArray, step: int) -> None:
        anim = self.animation
        if anim is None:
            return
        state = anim.state_at(t)
        self.room_scene.set_robot(WALKER, state.fixed, state.site, q,
                                  connection=str(self.app.connection_dd.value),
                                  locked=tuple(sorted(state.locked)))
        # the cloud of the move under way clear, the past ones (and the last one while the
        # robot locks or unlocks, sweeping nothing) faint, the later ones hidden
        current = int(anim.move_of_step[step]) if step >= 0 else -1
        moving = step >= 0 and current == step
        with self.server.atomic():
            for s, h in self._cloud_handles.items():
                h.visible = s <= current
                h.opacity = CLOUD_OPACITY if s == current and moving else PAST_CLOUD_OPACITY
        self.time_slider.value = round(t, 2)  # type: ignore[misc]
        st = self._reply.steps[step] if self._reply is not None and step >= 0 else None
        what = "" if st is None else st.kind + (
            f" {st.connector}" if st.connector else f" held at {st.fixed}")
        self.step_md.content = (f"walk step {step + 1}/{anim.timeline.n_steps} ({what}), "
                                f"t = {t:.2f} s; root `{state.fixed.value}` on "
                                f"`site {' '.join(map(str, state.site))}`")

    def _on_scrub(self, event: Any) -> None:
        if event.client is None:  # set by the player, not by a person
            return
        self.player.pause()
        self.player.seek(float(self.time_slider.value))

    def seek(self, t: float) -> WalkState | None:
        """Pause the walk at time ``t`` (s) and draw it; returns the state drawn."""
        self.player.pause()
        self.player.seek(t)
        return None if self.animation is None else self.animation.state_at(self.player.time)

    def _clear_walk(self) -> None:
        for s in list(self._cloud_handles):
            self.room_scene.remove_boxes(f"walk{s}")
        self._cloud_handles.clear()
        self.animation = None

    def _need_room(self) -> Room:
        if self.room is None:
            raise ValueError("room: expected a loaded room (press Load room), got none")
        return self.room

    def close(self) -> None:
        """Stop the walk's player thread."""
        self.player.close()
