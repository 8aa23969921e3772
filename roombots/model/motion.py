"""The servo motion law: joint trajectories of moves, batched.

All servos of a move start together. Under the default ``servo`` law each
servo follows the Webots position-servo law of the report (per time step
``DT``: ``v = P·(goal - current)``, clipped to the servo's maximum speed, then,
if an acceleration limit ``A`` is set, the change of ``v`` per step clipped to
``A·DT``). A servo that comes within ``arrival_tolerance`` of its goal stops
exactly on it. Under the ``constant`` law (report 3.3) each servo turns at its
full speed until it arrives.

Between two samples the joints move linearly (the velocity is constant during
a step), which is what the cloud code bounds.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import FloatArray, IntArray
from roombots.model.kinematics import as_joint_batch


class MotionLaw(enum.StrEnum):
    """How the servos move between two joint vectors."""

    SERVO = "servo"
    CONSTANT = "constant"


@dataclass(frozen=True)
class MotionSettings:
    """Parameters of the motion law (defaults from ROOMBOTS_MODEL.md, "Motion")."""

    law: MotionLaw = MotionLaw.SERVO
    p_gain: float = model.SERVO_P
    acceleration: float | None = None
    """Acceleration limit A (rad/s²); ``None`` for none."""
    dt: float = model.DT
    arrival_tolerance: float = 1e-3
    """A servo within this angle of its goal (rad) stops on it."""
    max_duration: float = 120.0
    """A move longer than this (s) is an error, not an endless loop."""

    def __post_init__(self) -> None:
        if not self.p_gain > 0:
            raise ValueError(f"p_gain: expected > 0, got {self.p_gain}")
        if not self.dt > 0:
            raise ValueError(f"dt: expected > 0, got {self.dt}")
        if self.acceleration is not None and not self.acceleration > 0:
            raise ValueError(f"acceleration: expected > 0 or None, got {self.acceleration}")
        if not self.arrival_tolerance > 0:
            raise ValueError(
                f"arrival_tolerance: expected > 0, got {self.arrival_tolerance}"
            )

    def key(self) -> dict[str, object]:
        """The parameters as a JSON-able dict (for hashes and the database)."""
        return {
            "law": self.law.value, "p_gain": self.p_gain,
            "acceleration": self.acceleration, "dt": self.dt,
            "arrival_tolerance": self.arrival_tolerance,
        }


DEFAULT_MOTION = MotionSettings()


@dataclass(frozen=True)
class Trajectories:
    """Joint trajectories of N moves sampled every ``dt``, padded to a common length.

    Attributes:
        q: joint vectors (rad), shape (N, T, 6); a move that has ended repeats its
            last sample.
        n_samples: number of samples of each move (including the start), shape (N,).
        dt: sampling period (s).
    """

    q: FloatArray
    n_samples: IntArray
    dt: float

    @property
    def durations(self) -> FloatArray:
        """Duration of each move (s), shape (N,)."""
        return (self.n_samples - 1) * self.dt

    def times(self) -> FloatArray:
        """Time stamps of the samples (s), shape (T,)."""
        return np.arange(self.q.shape[1]) * self.dt

    def single(self, i: int) -> tuple[FloatArray, FloatArray]:
        """Time stamps (T_i,) and joint vectors (T_i, 6) of move ``i``, unpadded."""
        n = int(self.n_samples[i])
        return np.arange(n) * self.dt, self.q[i, :n]


def simulate_moves(
    q_from: npt.ArrayLike,
    q_to: npt.ArrayLike,
    settings: MotionSettings = DEFAULT_MOTION,
) -> Trajectories:
    """Trajectories of moves from ``q_from`` to absolute targets ``q_to`` (rad), shape (N, 6).

    A move to an absolute target goes to that target, not to an equivalent
    angle modulo 2π; the last sample equals ``q_to`` exactly.
    """
    start = as_joint_batch(q_from, "q_from")
    goal = as_joint_batch(q_to, "q_to")
    if start.shape != goal.shape:
        raise ValueError(
            f"q_from and q_to: expected the same shape, got {start.shape} and {goal.shape}"
        )
    max_steps = int(np.ceil(settings.max_duration / settings.dt))
    if settings.law is MotionLaw.CONSTANT:
        return _constant_speed(start, goal, settings, max_steps)
    return _servo_law(start, goal, settings, max_steps)


def simulate_move_by(
    q_from: npt.ArrayLike, dq: npt.ArrayLike, settings: MotionSettings = DEFAULT_MOTION
) -> Trajectories:
    """Trajectories of moves that turn each joint by ``dq`` (rad), shape (N, 6)."""
    start = as_joint_batch(q_from, "q_from")
    return simulate_moves(start, start + as_joint_batch(dq, "dq"), settings)


def _servo_law(
    start: FloatArray, goal: FloatArray, settings: MotionSettings, max_steps: int
) -> Trajectories:
    dt = settings.dt
    vmax = model.MAX_SPEED
    cur = start.copy()
    v = np.zeros_like(cur)
    arrived = np.abs(goal - cur) < settings.arrival_tolerance
    cur[arrived] = goal[arrived]
    samples = [cur.copy()]
    n_samples = np.ones(len(cur), dtype=np.int64)
    step = 0
    while not arrived.all():
        step += 1
        if step > max_steps:
            raise ValueError(
                f"move: expected to end within max_duration={settings.max_duration} s"
            )
        v_new = np.clip(settings.p_gain * (goal - cur), -vmax, vmax)
        if settings.acceleration is not None:
            dv = settings.acceleration * dt
            v_new = np.clip(v_new, v - dv, v + dv)
        v = np.where(arrived, 0.0, v_new)
        cur = cur + v * dt
        now = ~arrived & (np.abs(goal - cur) < settings.arrival_tolerance)
        if settings.acceleration is not None:
            # with an acceleration limit a servo only stops where it can stop in one step
            now &= np.abs(v) <= settings.acceleration * dt + 1e-12
        cur[now] = goal[now]
        arrived |= now
        moving = ~arrived.all(axis=1)
        n_samples += (moving | now.any(axis=1)).astype(np.int64)
        samples.append(cur.copy())
    return Trajectories(np.stack(samples, axis=1), n_samples, dt)


def _constant_speed(
    start: FloatArray, goal: FloatArray, settings: MotionSettings, max_steps: int
) -> Trajectories:
    dt = settings.dt
    delta = goal - start
    steps_needed = np.ceil(np.abs(delta) / (model.MAX_SPEED * dt) - 1e-9).astype(np.int64)
    total = steps_needed.max(axis=1)
    t_max = int(total.max()) if len(total) else 0
    if t_max > max_steps:
        raise ValueError(f"move: expected to end within max_duration={settings.max_duration} s")
    k = np.arange(t_max + 1)[None, :, None]
    travel = np.minimum(k * model.MAX_SPEED * dt, np.abs(delta)[:, None, :])
    q = start[:, None, :] + np.sign(delta)[:, None, :] * travel
    done = k >= steps_needed[:, None, :]
    q = np.where(done, goal[:, None, :], q)
    return Trajectories(q, total + 1, dt)
