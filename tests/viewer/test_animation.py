"""Timelines of moves, paths and programs; the player."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from roombots import model
from roombots.model.motion import simulate_moves
from viewer.animation import (
    Player,
    timeline_from_moves,
    timeline_from_path,
    timeline_from_program,
)
from viewer.client import PathReply, PathStep, ProgramReply


def _path(moves: list[tuple[list[float], list[float]]]) -> PathReply:
    steps = tuple(
        PathStep(np.array(a, float), np.array(b, float), np.array([[0, 0, s]]), 1.0)
        for s, (a, b) in enumerate(moves)
    )
    path = np.array([moves[0][0]] + [b for _, b in moves], float)
    return PathReply("found", path, tuple(range(len(path))), steps, 3.0, 10, 1.0)


def test_path_timeline_chains_the_servo_moves() -> None:
    reply = _path([([0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]), ([0, 0, 1, 1, 0, 0],
                                                               [0, 0, -1, 1, 0, 0])])
    tl = timeline_from_path(reply)
    assert tl.n_steps == 2
    qf = model.rad_from_move(np.array([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]], float))
    dq = model.wrap_angle(model.rad_from_move(np.array([[0, 0, 1, 1, 0, 0],
                                                        [0, 0, -1, 1, 0, 0]], float)) - qf)
    traj = simulate_moves(qf, qf + dq)
    assert tl.duration == pytest.approx(float(traj.durations.sum()))
    np.testing.assert_allclose(tl.q[0], qf[0])
    # S2_0 from 1 to -1 (move units) turns by +1 (wrapped), ending at 2 = -1 mod 3.
    np.testing.assert_allclose(tl.q[-1], model.rad_from_move([0, 0, 2, 1, 0, 0]), atol=1e-12)
    assert tl.step_starts[1] == pytest.approx(float(traj.durations[0]))
    assert tl.step_at(0.0) == 0 and tl.step_at(tl.duration) == 1
    assert (np.diff(tl.step) >= 0).all()
    np.testing.assert_array_equal(tl.step_clouds[1], [[0, 0, 1]])


def test_q_at_interpolates_between_samples() -> None:
    tl = timeline_from_moves(np.zeros((1, 6)), model.rad_from_move([[1, 0, 0, 0, 0, 0]]))
    for i in (0, 5, len(tl.times) - 1):
        np.testing.assert_allclose(tl.q_at(float(tl.times[i])), tl.q[i], atol=1e-12)
    mid = 0.5 * (tl.times[3] + tl.times[4])
    np.testing.assert_allclose(tl.q_at(float(mid)), 0.5 * (tl.q[3] + tl.q[4]), atol=1e-12)
    np.testing.assert_allclose(tl.q_at(1e9), tl.q[-1])


def test_direct_move_goes_to_the_absolute_target() -> None:
    target = model.rad_from_move([[0, 3, 0, 0, 0, 0]])
    tl = timeline_from_moves(np.zeros((1, 6)), target, wrap=False)
    np.testing.assert_allclose(tl.q[-1], target[0])


def test_program_timeline_finds_move_starts() -> None:
    t = np.arange(0, 40) * 0.1
    q = np.zeros((40, 6))
    q[5:15, 0] = np.linspace(0.1, 1.0, 10)
    q[15:, 0] = 1.0
    q[25:35, 1] = np.linspace(0.1, 1.0, 10)
    q[35:, 1] = 1.0
    moves = ({"line": 1, "cloud": [[0, 0, 0]]}, {"line": 3, "cloud": [[0, 0, 1]]})
    tl = timeline_from_program(ProgramReply(3.9, t, q, moves, (), ()))
    np.testing.assert_allclose(tl.step_starts, [0.4, 2.4])
    assert tl.step_at(1.0) == 0 and tl.step_at(3.0) == 1
    given = ({"line": 1, "start_s": 0.0}, {"line": 3, "start_s": 2.0})
    assert timeline_from_program(ProgramReply(3.9, t, q, given, (), ())).step_starts[1] == 2.0


def test_player_plays_to_the_end_and_seeks() -> None:
    frames: list[tuple[float, int]] = []
    done = threading.Event()
    tl = timeline_from_moves(np.zeros((2, 6)), model.rad_from_move([[0.05, 0, 0, 0, 0, 0],
                                                                    [0.1, 0, 0, 0, 0, 0]]))

    def on_frame(t: float, q: np.ndarray, step: int) -> None:
        frames.append((t, step))
        np.testing.assert_allclose(q, tl.q_at(t))
        if t >= tl.duration:
            done.set()

    player = Player(on_frame)
    try:
        player.speed = 8.0
        player.load(tl)
        assert done.wait(10.0), "the player did not reach the end"
        assert not player.playing or player.time == tl.duration
        times = [f[0] for f in frames]
        assert times == sorted(times)
        assert frames[-1][1] == 1
        player.seek(0.0)
        assert frames[-1] == (0.0, 0)
        assert player.last_error is None
    finally:
        player.close()
