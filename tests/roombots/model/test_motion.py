"""The servo motion law of roombots/model/motion.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from roombots import model
from roombots.model.motion import MotionLaw, MotionSettings, simulate_move_by, simulate_moves

joint_batches = st.integers(1, 8).flatmap(
    lambda n: st.tuples(arrays(np.float64, (n, 6), elements=st.floats(-6.0, 6.0)),
                        arrays(np.float64, (n, 6), elements=st.floats(-6.0, 6.0)))
)
laws = st.sampled_from([
    MotionSettings(),
    MotionSettings(acceleration=5.0),
    MotionSettings(p_gain=40.0),
    MotionSettings(law=MotionLaw.CONSTANT),
])


def _velocities(q: np.ndarray, dt: float) -> np.ndarray:
    return np.diff(q, axis=1) / dt


def _arrival_sample(q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Index of the first sample of the final run at the goal, shape (N, 6)."""
    at_goal = q == goal[:, None, :]
    return q.shape[1] - np.argmax(~at_goal[:, ::-1, :], axis=1)


@settings(max_examples=40, deadline=None)
@given(moves=joint_batches, motion=laws)
def test_ends_exactly_on_target_and_stays(moves: tuple[np.ndarray, np.ndarray],
                                          motion: MotionSettings) -> None:
    start, goal = moves
    tr = simulate_moves(start, goal, motion)
    assert np.array_equal(tr.q[:, -1], goal)
    for i in range(len(start)):
        times, q = tr.single(i)
        assert np.array_equal(q[-1], goal[i])
        # servos already within the arrival tolerance start on their goal
        near = np.abs(start[i] - goal[i]) < motion.arrival_tolerance
        if motion.law is MotionLaw.SERVO:
            assert np.array_equal(q[0], np.where(near, goal[i], start[i]))
        else:
            assert np.array_equal(q[0][~near], start[i][~near])
        np.testing.assert_allclose(np.diff(times), motion.dt)
        assert len(q) == 1 or not np.array_equal(q[-2], goal[i])  # no idle padding kept
    np.testing.assert_allclose(tr.durations, (tr.n_samples - 1) * motion.dt)


@settings(max_examples=40, deadline=None)
@given(moves=joint_batches, motion=laws)
def test_speed_never_above_the_servo_limit(moves: tuple[np.ndarray, np.ndarray],
                                           motion: MotionSettings) -> None:
    start, goal = moves
    tr = simulate_moves(start, goal, motion)
    v = np.abs(_velocities(tr.q, motion.dt))
    # the arrival snap moves a servo by at most arrival_tolerance more in its last step
    slack = motion.arrival_tolerance / motion.dt
    assert np.all(v <= model.MAX_SPEED + slack + 1e-9)
    ia = _arrival_sample(tr.q, goal)
    k = np.arange(v.shape[1])[None, :, None]
    moving = k < ia[:, None, :] - 1
    assert np.all(v[moving] <= np.broadcast_to(model.MAX_SPEED, v.shape)[moving] + 1e-9)


@pytest.mark.parametrize("limit", [2.0, 5.0, 30.0])
def test_acceleration_limit_respected_while_moving(limit: float) -> None:
    rng = np.random.default_rng(1)
    start, goal = rng.uniform(-4, 4, (100, 6)), rng.uniform(-4, 4, (100, 6))
    motion = MotionSettings(acceleration=limit)
    tr = simulate_moves(start, goal, motion)
    v = np.concatenate([np.zeros((100, 1, 6)), _velocities(tr.q, motion.dt)], axis=1)
    dv = np.abs(np.diff(v, axis=1)) / motion.dt  # dv[:, k] = change into step k
    ia = _arrival_sample(tr.q, goal)
    k = np.arange(dv.shape[1])[None, :, None]
    before_arrival = k < ia[:, None, :] - 1
    assert before_arrival.any()
    assert dv[before_arrival].max() <= limit * (1 + 1e-9)
    # and it matters: without the limit the servos accelerate much harder
    free = simulate_moves(start, goal, MotionSettings())
    v_free = np.diff(free.q[:, :2], axis=1) / motion.dt
    assert np.abs(v_free).max() / motion.dt > limit


def test_servo_law_first_step() -> None:
    start = np.zeros(6)
    goal = np.array([0.05, 2.0, -2.0, 0.0, -0.01, 1.0])
    tr = simulate_moves(start, goal)
    v = np.clip(model.SERVO_P * goal, -model.MAX_SPEED, model.MAX_SPEED)
    np.testing.assert_allclose(tr.q[0, 1], np.where(np.abs(goal) < 1e-3, goal, v * model.DT))


@settings(max_examples=40, deadline=None)
@given(moves=joint_batches)
def test_constant_speed_durations(moves: tuple[np.ndarray, np.ndarray]) -> None:
    start, goal = moves
    motion = MotionSettings(law=MotionLaw.CONSTANT)
    tr = simulate_moves(start, goal, motion)
    steps = np.ceil(np.abs(goal - start) / (model.MAX_SPEED * motion.dt) - 1e-9)
    assert np.array_equal(tr.n_samples - 1, steps.max(axis=1).astype(np.int64))
    v = np.abs(_velocities(tr.q, motion.dt))
    assert np.all(v <= model.MAX_SPEED + 1e-9)


def test_constant_speed_full_turn_takes_the_servo_period() -> None:
    motion = MotionSettings(law=MotionLaw.CONSTANT)
    tr = simulate_moves(np.zeros(6), np.full(6, 2 * math.pi), motion)
    # S servos: 2π in 3 s, M servos in 2 s -> the move lasts 3 s (rounded up to a step)
    assert tr.durations[0] == pytest.approx(math.ceil(3.0 / motion.dt - 1e-9) * motion.dt)


def test_move_by_turns_by_the_difference() -> None:
    start = np.array([0.0, 3.0, -3.0, 0.5, 0.0, 0.0])
    dq = np.array([2 * math.pi, 0.0, 0.0, -0.5, 1.0, 0.0])
    tr = simulate_move_by(start, dq)
    np.testing.assert_allclose(tr.q[0, -1], start + dq)
    assert tr.durations[0] >= 2 * math.pi / model.S_MAX_SPEED  # not the equivalent 0-turn


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"p_gain": 0.0}, "p_gain"), ({"dt": -1.0}, "dt"), ({"acceleration": 0.0}, "acceleration"),
     ({"arrival_tolerance": 0.0}, "arrival_tolerance")],
)
def test_bad_settings_raise(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MotionSettings(**kwargs)  # type: ignore[arg-type]


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="q_from"):
        simulate_moves(np.zeros((2, 5)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="same shape"):
        simulate_moves(np.zeros((2, 6)), np.zeros((3, 6)))
    with pytest.raises(ValueError, match="max_duration"):
        simulate_moves(np.zeros(6), np.full(6, 100.0), MotionSettings(max_duration=1.0))
