"""Following a room of the supervisor live, and simulated robots that walk in it (issue 15).

- :class:`EventFollower`: a background thread that follows ``GET /v1/rooms/{room}/events``
  (Server-Sent Events), calls ``on_event`` for every event in order, and reconnects from
  the last seq it saw (``after``), so nothing is missed; :meth:`EventFollower.stop` ends it.
- :class:`SimulatedRobot` / :class:`FleetSimulator`: robots whose tokens the viewer holds
  (it created them, or was given them). Each one asks ``POST .../walk`` for its goal and
  then *is* the robot: it reports each step ``done`` at its simulated time (the step's
  ``duration_s``, ``LOCK_S`` for a lock or an unlock, divided by the clock's ``speed``),
  asks again after a ``wait``/``yield`` (or when a rolling horizon runs out), and gives up
  after ``max_attempts`` answers without a plan. While a move runs, :meth:`pose` says where
  the robot is between two reports (joints interpolated along the move's path), so the
  viewer can show it moving; the room state is still the supervisor's.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

from roombots import model
from roombots.model.constants import FloatArray
from viewer.client import RoomClient, RoomEvent, RoomWalkReply, SupervisorError, parse_sse


class EventFollower:
    """Follow the events of ``room`` in a daemon thread, from seq ``after`` on.

    ``on_event`` runs in the follower's thread for each event, in seq order; ``on_error``
    gets a message when the stream fails (it then retries every ``retry_s``). The stream is
    read with a ``read_timeout_s`` timeout so that :meth:`stop` ends the thread within about
    that time; an idle stream is simply re-opened from the last seq."""

    def __init__(self, client: RoomClient, room: str, on_event: Callable[[RoomEvent], None],
                 after: int = 0, on_error: Callable[[str], None] | None = None,
                 poll_ms: float = 50.0, read_timeout_s: float = 1.0,
                 retry_s: float = 0.5) -> None:
        self.client = client
        self.room = room
        self.on_event = on_event
        self.on_error = on_error
        self.last_seq = int(after)
        self.poll_ms = poll_ms
        self.read_timeout_s = read_timeout_s
        self.retry_s = retry_s
        self.events_seen = 0
        self.connected = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"events-{room}", daemon=True)

    def start(self) -> EventFollower:
        self._thread.start()
        return self

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread (waits for it up to ``timeout_s``)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        http = self.client.client._http
        path = f"/v1/rooms/{self.room}/events"
        timeout = httpx.Timeout(10.0, read=self.read_timeout_s)
        while not self._stop.is_set():
            try:
                with http.stream("GET", path, params={"after": self.last_seq,
                                                      "poll_ms": self.poll_ms},
                                 timeout=timeout) as response:
                    if response.status_code >= 400:
                        response.read()
                        from viewer.client import _detail

                        raise SupervisorError(f"GET {path} -> {response.status_code}: "
                                              f"{_detail(response)}", response.status_code)
                    self.connected = True
                    for ev in parse_sse(response.iter_lines()):
                        if ev.seq <= self.last_seq:
                            continue
                        self.last_seq = ev.seq
                        self.events_seen += 1
                        self.on_event(ev)
                        if self._stop.is_set():
                            return
            except httpx.ReadTimeout:
                continue  # an idle stream: open it again from the last seq
            except (httpx.HTTPError, SupervisorError) as exc:
                self.connected = False
                if self.on_error is not None:
                    self.on_error(f"events of room {self.room!r}: {exc}")
                self._stop.wait(self.retry_s)


def step_duration_s(step: dict[str, Any]) -> float:
    """Simulated time of one walk step (s): a move's ``duration_s``, a lock or an unlock
    ``LOCK_S``."""
    if step.get("kind") == "move":
        return float(step.get("duration_s", 0.0))
    return float(model.LOCK_S)


def pose_along(step: dict[str, Any], fraction: float) -> FloatArray:
    """Joints (move units), shape (6,), a ``fraction`` (0..1) of the way along a move
    step's path of milestones (each segment's share of the time proportional to its largest
    joint turn)."""
    path = np.asarray(step["path"], dtype=np.float64).reshape(-1, 6)
    if len(path) == 1:
        return path[0].copy()
    seg = np.abs(np.diff(path, axis=0)).max(axis=1)
    total = float(seg.sum())
    if total <= 0:
        return path[-1].copy()
    cum = np.concatenate([[0.0], np.cumsum(seg)]) / total
    f = min(max(float(fraction), 0.0), 1.0)
    k = min(int(np.searchsorted(cum, f, side="right")) - 1, len(seg) - 1)
    local = 0.0 if seg[k] == 0 else (f - cum[k]) / (seg[k] / total)
    out: FloatArray = path[k] + min(max(local, 0.0), 1.0) * (path[k + 1] - path[k])
    return out


@dataclass
class SimulatedRobot:
    """A robot of the room the viewer drives: its id, token and goal site [7].

    Attributes:
        status: ``idle``, ``planning``, ``moving``, ``waiting``, ``done``, ``gave_up``,
            ``error``.
        walks: walk requests made; waits: ``wait``/``yield`` answers; done_steps: steps
            reported done.
        last: the last walk answer.
    """

    id: int
    token: str
    goal: tuple[int, ...]
    name: str = ""
    status: str = "idle"
    walks: int = 0
    waits: int = 0
    done_steps: int = 0
    message: str = ""
    last: RoomWalkReply | None = None
    _move: tuple[dict[str, Any], float, float] | None = field(default=None, repr=False)
    """(the move step in progress, its start (monotonic s), its length (real s))."""

    def pose(self, now: float | None = None) -> tuple[str, tuple[int, ...], FloatArray] | None:
        """Where the robot is in the move in progress: (fixed, site, joints (move units));
        ``None`` between moves."""
        mv = self._move
        if mv is None:
            return None
        step, t0, length = mv
        t = time.monotonic() if now is None else now
        f = 1.0 if length <= 0 else (t - t0) / length
        return str(step["fixed"]), tuple(int(v) for v in step["site"]), pose_along(step, f)


@dataclass(frozen=True)
class SimSettings:
    """The simulated clock and the robots' patience.

    Attributes:
        speed: the clock's acceleration (a 5.6 s move takes 5.6 / speed s).
        horizon: reserve k steps at a time (``None``: the whole plan).
        retry_s: pause before asking again after a ``wait``/``yield``/no plan.
        max_attempts: answers without a plan in a row before a robot gives up.
    """

    speed: float = 4.0
    horizon: int | None = 3
    retry_s: float = 0.3
    max_attempts: int = 60

    def __post_init__(self) -> None:
        if not (self.speed > 0 and np.isfinite(self.speed)):
            raise ValueError(f"speed: expected a positive finite clock factor, got {self.speed}")
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"horizon: expected >= 1 or None, got {self.horizon}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts: expected >= 1, got {self.max_attempts}")


class FleetSimulator:
    """Simulated robots walking to their goals in one room, one thread each."""

    def __init__(self, client: RoomClient, room: str, robots: Sequence[SimulatedRobot],
                 settings: SimSettings = SimSettings()) -> None:
        self.client = client
        self.room = room
        self.robots = list(robots)
        self.settings = settings
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self) -> FleetSimulator:
        for rb in self.robots:
            t = threading.Thread(target=self._drive, args=(rb,), name=f"sim-robot-{rb.id}",
                                 daemon=True)
            self._threads.append(t)
            t.start()
        return self

    @property
    def running(self) -> bool:
        return any(t.is_alive() for t in self._threads)

    @property
    def finished(self) -> bool:
        """Every robot done, gave up or failed (its thread over)."""
        return bool(self._threads) and not self.running

    def wait(self, timeout_s: float) -> bool:
        """Wait for every robot's thread; whether they all ended in time."""
        deadline = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        return not self.running

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop driving (the robots keep what the supervisor granted them)."""
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=timeout_s)

    def poses(self) -> dict[int, tuple[str, tuple[int, ...], FloatArray]]:
        """The robots in a move now: id -> (fixed, site, joints (move units))."""
        out = {}
        now = time.monotonic()
        for rb in self.robots:
            p = rb.pose(now)
            if p is not None:
                out[rb.id] = p
        return out

    def _sleep(self, seconds: float) -> bool:
        """Sleep; whether the simulator was stopped meanwhile."""
        return self._stop.wait(max(0.0, seconds))

    def _drive(self, rb: SimulatedRobot) -> None:
        s = self.settings
        misses = 0
        try:
            while not self._stop.is_set():
                rb.status = "planning"
                ans = self.client.walk(self.room, rb.id, rb.token, rb.goal, s.horizon)
                rb.walks += 1
                rb.last = ans
                if ans.status == "planning":  # the supervisor goes on planning: ask again
                    rb.message = "planning"
                    if self._sleep((ans.retry_after_ms or 50.0) / 1e3):
                        return
                    continue
                if ans.status != "found" or ans.reservation is None:
                    misses += 1
                    rb.message = f"{ans.status}: {ans.reason}"
                    if ans.status in ("wait", "yield"):
                        rb.waits += 1
                        rb.status = "waiting"
                    if misses >= s.max_attempts:
                        rb.status = "gave_up"
                        return
                    if self._sleep(s.retry_s):
                        return
                    continue
                misses = 0
                rb.message = ""
                first, last = ans.reservation.steps
                if first >= last:  # nothing left to do: already at the goal
                    rb.status = "done"
                    return
                rb.status = "moving"
                plan_done = False
                for i in range(first, last):
                    step = ans.steps[i]
                    length = step_duration_s(step) / s.speed
                    if step.get("kind") == "move":
                        rb._move = (step, time.monotonic(), length)
                    stopped = self._sleep(length)
                    if stopped:
                        return
                    out = self.client.progress(self.room, rb.id, rb.token, i, "done")
                    rb._move = None
                    rb.done_steps += 1
                    plan_done = bool(out.get("plan_done"))
                if plan_done or last >= len(ans.steps):
                    rb.status = "done"
                    return
        except SupervisorError as exc:
            rb.status = "error"
            rb.message = str(exc)
        finally:
            rb._move = None


def robot_colour(robot_id: int) -> tuple[int, int, int]:
    """A colour per robot (reservations, the robot's mark, the list)."""
    palette = ((230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
               (70, 240, 240), (240, 50, 230), (210, 245, 60), (0, 128, 128), (170, 110, 40))
    return palette[(int(robot_id) - 1) % len(palette)]
