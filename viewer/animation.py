"""Animation of a move, a path or a program: a timeline of joint vectors and a player.

A :class:`Timeline` is sampled joint vectors (rad) with their times and, for each
sample, the step (move) it belongs to, so that the viewer can show the cloud of each
step as the metamodule passes through it. Path steps are simulated with the servo law
(:func:`roombots.model.motion.simulate_moves`, all steps in one batch); a program's
trajectory comes already timed from ``/v1/programs``.

The :class:`Player` advances time in a background thread (play, pause, scrub, speed)
and calls back with ``(t, q, step)`` on every frame.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import FloatArray, IntArray
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves
from viewer.client import PathReply, ProgramReply


@dataclass(frozen=True)
class Timeline:
    """Joint vectors over time.

    Attributes:
        times: sample times (s), increasing, shape (T,), ``times[0] == 0``.
        q: joint vectors (rad), shape (T, 6).
        step: index of the step each sample belongs to, shape (T,).
        step_starts: start time of each step (s), shape (S,).
        step_clouds: the cloud of each step, world boxes shape (M_s, 3).
        label: what it animates ("path", "move", "program").
        roots: the root of each sample, 0 (C0X) or 1 (C3X), shape (T,), or ``None`` (C0X).
        root2world: the root frame of each step in the world, shape (S, 4, 4), or ``None``.
        step_backward: whether each step is rooted at C3X, shape (S,), or ``None``
            (then ``roots`` decides).
        plate_events: a program's plate events (time_s, plate, action, plate2world,
            connector), in time order.
    """

    times: FloatArray
    q: FloatArray
    step: IntArray
    step_starts: FloatArray
    step_clouds: tuple[IntArray, ...]
    label: str
    roots: IntArray | None = None
    root2world: FloatArray | None = None
    plate_events: tuple[dict[str, Any], ...] = ()
    step_backward: npt.NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if len(self.times) == 0 or self.q.shape != (len(self.times), 6):
            raise ValueError(
                f"timeline: expected T >= 1 times and joint vectors of shape (T, 6), got "
                f"{self.times.shape} and {self.q.shape}"
            )
        if np.any(np.diff(self.times) < 0):
            raise ValueError("timeline: expected non-decreasing times")

    @property
    def duration(self) -> float:
        """Length of the timeline (s)."""
        return float(self.times[-1] - self.times[0])

    @property
    def n_steps(self) -> int:
        """Number of steps (moves)."""
        return len(self.step_starts)

    def q_at(self, t: float) -> FloatArray:
        """Joint vector at time ``t`` (s), linearly interpolated, shape (6,)."""
        tt = float(np.clip(t, self.times[0], self.times[-1]))
        i = int(np.searchsorted(self.times, tt, side="right")) - 1
        i = min(max(i, 0), len(self.times) - 1)
        if i == len(self.times) - 1:
            return self.q[i].copy()
        t0, t1 = self.times[i], self.times[i + 1]
        w = 0.0 if t1 <= t0 else (tt - t0) / (t1 - t0)
        return (1.0 - w) * self.q[i] + w * self.q[i + 1]

    def sample_at(self, t: float) -> int:
        """Index of the last sample at or before time ``t`` (s)."""
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        return min(max(i, 0), len(self.times) - 1)

    def root_at(self, t: float) -> tuple[bool, FloatArray | None]:
        """Whether the chain is rooted at C3X at time ``t``, and its root frame (4, 4)."""
        backward = bool(self.roots[self.sample_at(t)] == 1) if self.roots is not None else False
        if self.step_backward is not None and self.n_steps:
            backward = bool(self.step_backward[self.step_at(t)])
        if self.root2world is None or self.n_steps == 0:
            return backward, None
        return backward, self.root2world[self.step_at(t)]

    def plates_at(self, t: float) -> dict[int, tuple[FloatArray, int | None]]:
        """Each plate's last event at or before ``t``: its pose (4, 4) and holding connector."""
        state: dict[int, tuple[FloatArray, int | None]] = {}
        for e in self.plate_events:
            if float(e.get("time_s", 0.0)) > t + 1e-9:
                break
            held = e.get("connector") if e.get("action") == "grab" else None
            state[int(e["plate"])] = (np.asarray(e["plate2world"], dtype=np.float64), held)
        return state

    def step_at(self, t: float) -> int:
        """The step under way at time ``t`` (s); -1 when there are no steps."""
        if self.n_steps == 0:
            return -1
        s = int(np.searchsorted(self.step_starts, t, side="right")) - 1
        return min(max(s, 0), self.n_steps - 1)


def timeline_from_moves(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, clouds: Sequence[npt.ArrayLike] | None = None,
    motion: MotionSettings = DEFAULT_MOTION, wrap: bool = True, label: str = "path",
) -> Timeline:
    """Timeline of consecutive moves ``q_from[s] -> q_to[s]`` (rad), shape (S, 6).

    With ``wrap`` (milestone moves) each joint turns by the difference wrapped to
    (-π, π]; each move starts where the previous one ended (so a joint may keep turning
    past π). Without it each move goes to its absolute target.
    """
    qf = np.asarray(q_from, dtype=np.float64).reshape(-1, 6)
    qt = np.asarray(q_to, dtype=np.float64).reshape(-1, 6)
    if qf.shape != qt.shape:
        raise ValueError(f"moves: expected as many starts as goals, got {qf.shape} and {qt.shape}")
    if clouds is not None and len(clouds) != len(qf):
        raise ValueError(f"clouds: expected one per move ({len(qf)}), got {len(clouds)}")
    if len(qf) == 0:
        raise ValueError("moves: expected at least one move")
    delta = model.wrap_angle(qt - qf) if wrap else qt - qf
    # Chain the moves: each starts at the previous end.
    starts = qf[0] + np.concatenate([np.zeros((1, 6)), np.cumsum(delta, axis=0)[:-1]])
    traj = simulate_moves(starts, starts + delta, motion)
    times: list[FloatArray] = []
    qs: list[FloatArray] = []
    steps: list[IntArray] = []
    step_starts = np.zeros(len(qf))
    t0 = 0.0
    for s in range(len(qf)):
        ts, q = traj.single(s)
        first = 0 if s == 0 else 1  # the start of a move is the end of the previous one
        times.append(ts[first:] + t0)
        qs.append(q[first:])
        steps.append(np.full(len(ts) - first, s, dtype=np.int64))
        step_starts[s] = t0
        t0 += float(ts[-1])
    cl = tuple(
        np.asarray(c, dtype=np.int64).reshape(-1, 3) for c in (clouds or [[]] * len(qf))
    )
    return Timeline(
        np.concatenate(times), np.concatenate(qs), np.concatenate(steps), step_starts, cl, label
    )


def timeline_from_path(reply: PathReply, motion: MotionSettings = DEFAULT_MOTION) -> Timeline:
    """Timeline of a found path: its steps (move units) under the servo law, with their clouds."""
    if not reply.steps:
        q = model.rad_from_move(reply.path[:1] if len(reply.path) else np.zeros((1, 6)))
        return Timeline(np.zeros(1), q, np.zeros(1, dtype=np.int64), np.zeros(0), (), "path")
    qf = model.rad_from_move(np.stack([s.q_from for s in reply.steps]))
    qt = model.rad_from_move(np.stack([s.q_to for s in reply.steps]))
    return timeline_from_moves(qf, qt, [s.cloud for s in reply.steps], motion, label="path")


def world_boxes(boxes: npt.ArrayLike, root2world: npt.ArrayLike) -> IntArray:
    """Boxes (N, 3) of a root frame as world boxes, through ``root2world`` (4, 4)."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(root2world, dtype=np.float64)
    centres = b * model.BOX @ t[:3, :3].T + t[:3, 3]
    return np.rint(centres / model.BOX).astype(np.int64)


def timeline_from_program(reply: ProgramReply) -> Timeline:
    """Timeline of a program's trajectory; each move's cloud shows from the move's start.

    A move starts at its ``t_start`` (or ``start_s``) when the reply gives it; otherwise
    the moves are spread over the trajectory in order (where the joints start moving
    again). Clouds (root frame of their move) are drawn in the world through the move's
    ``root2world`` when given.
    """
    times = reply.times - (reply.times[0] if len(reply.times) else 0.0)
    q = reply.q
    if len(times) == 0:
        raise ValueError("program: expected a trajectory with at least one sample")
    starts: list[float] = []
    clouds: list[IntArray] = []
    frames: list[FloatArray] = []
    backward: list[bool] = []
    for m in reply.moves:
        backward.append(str(m.get("root", "C0X")).upper() == "C3X")
        start = m.get("t_start", m.get("start_s"))
        starts.append(float(start) if start is not None else np.nan)
        r2w = np.asarray(m.get("root2world") if m.get("root2world") is not None else np.eye(4),
                         dtype=np.float64)
        frames.append(r2w)
        clouds.append(world_boxes(m.get("cloud") or [], r2w))
    st: FloatArray = np.asarray(starts, dtype=np.float64)
    if len(st) and np.isnan(st).any():
        st = _move_starts_from_motion(times, q, len(st))
    step = (
        np.clip(np.searchsorted(st, times, side="right") - 1, 0, None).astype(np.int64)
        if len(st) else np.zeros(len(times), dtype=np.int64)
    )
    events = tuple(sorted(reply.plate_events, key=lambda e: float(e.get("time_s", 0.0))))
    return Timeline(times, q, step, st, tuple(clouds), "program", roots=reply.roots,
                    root2world=np.stack(frames) if frames else None, plate_events=events,
                    step_backward=np.asarray(backward, dtype=bool) if backward else None)


def _move_starts_from_motion(times: FloatArray, q: FloatArray, n_moves: int) -> FloatArray:
    """Start times of ``n_moves`` moves: the samples where the joints start moving again."""
    if len(times) < 2:
        return np.zeros(n_moves)
    moving = np.any(np.abs(np.diff(q, axis=0)) > 1e-9, axis=1)
    onsets = np.flatnonzero(moving & ~np.concatenate([[False], moving[:-1]]))
    found = [float(times[i]) for i in onsets[:n_moves]]
    while len(found) < n_moves:
        found.append(found[-1] if found else 0.0)
    return np.maximum.accumulate(np.asarray(found))


FrameCallback = Callable[[float, FloatArray, int], None]


@dataclass(frozen=True)
class PlayerSettings:
    """Frame rate and the speeds offered."""

    fps: float = 30.0
    speeds: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
    loop: bool = False


class Player:
    """Plays a timeline in a background thread; every frame calls ``on_frame(t, q, step)``."""

    def __init__(self, on_frame: FrameCallback, settings: PlayerSettings = PlayerSettings()):
        self.settings = settings
        self._on_frame = on_frame
        self._timeline: Timeline | None = None
        self._t = 0.0
        self.speed = 1.0
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.RLock()
        self._thread = threading.Thread(target=self._run, name="viewer-player", daemon=True)
        self.frames_drawn = 0
        self.last_error: str | None = None
        self._resumed = False
        self._thread.start()

    @property
    def timeline(self) -> Timeline | None:
        """The loaded timeline."""
        return self._timeline

    @property
    def time(self) -> float:
        """Current time in the timeline (s)."""
        return self._t

    @property
    def playing(self) -> bool:
        """Whether time is running."""
        return self._playing.is_set()

    def load(self, timeline: Timeline, play: bool = True) -> None:
        """Replace the timeline, draw its first frame and (by default) start playing."""
        with self._lock:
            self._timeline = timeline
            self._t = 0.0
            self._draw()
        if play:
            self.play()
        else:
            self.pause()

    def play(self) -> None:
        """Run time (from the start when at the end)."""
        tl = self._timeline
        if tl is None:
            return
        with self._lock:
            if self._t >= tl.duration:
                self._t = 0.0
            self._resumed = True
        self._playing.set()

    def pause(self) -> None:
        """Stop time where it is; no frame of the running time is drawn after this returns."""
        with self._lock:
            self._playing.clear()

    def seek(self, t: float) -> None:
        """Jump to time ``t`` (s), clipped to the timeline, and draw it."""
        tl = self._timeline
        if tl is None:
            return
        with self._lock:
            self._t = float(np.clip(t, 0.0, tl.duration))
            self._draw()

    def close(self) -> None:
        """Stop the thread."""
        self._stop.set()
        self._playing.set()
        self._thread.join(timeout=2.0)

    def _draw(self) -> None:
        """Draw the current time (the caller holds the lock)."""
        tl = self._timeline
        if tl is None:
            return
        t = self._t
        self._on_frame(t, tl.q_at(t), tl.step_at(t))
        self.frames_drawn += 1

    def _run(self) -> None:
        period = 1.0 / self.settings.fps
        last = time.monotonic()
        while not self._stop.is_set():
            if not self._playing.wait(timeout=0.2):
                last = time.monotonic()
                continue
            if self._stop.is_set():
                break
            now = time.monotonic()
            dt, last = now - last, now
            with self._lock:  # frames are drawn under the lock, so pause() is final
                if self._resumed:  # time paused does not count
                    dt, self._resumed = 0.0, False
                tl = self._timeline
                if tl is not None and self._playing.is_set():
                    self._t += dt * self.speed
                    end = self._t >= tl.duration
                    if end:
                        self._t = 0.0 if self.settings.loop else tl.duration
                    try:
                        self._draw()
                    except Exception as exc:  # a failed frame stops playing, not the thread
                        self.last_error = f"frame at t={self._t:.2f} s failed: {exc!r}"
                        self._playing.clear()
                    if end and not self.settings.loop:
                        self._playing.clear()
            time.sleep(max(0.0, period - (time.monotonic() - now)))
