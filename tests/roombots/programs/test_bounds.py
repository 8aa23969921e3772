"""Bounds before work: huge, tiny and non-finite numbers in every instruction either run or
are a ``ProgramError`` (a ``ValueError``) naming the line and what was expected, never another
exception, and a ``step`` or a move past its bound is refused before anything is allocated."""

from __future__ import annotations

import re
import tracemalloc

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from roombots.programs.instructions import MAX_ARGUMENT, ProgramError, parse_program
from roombots.programs.runner import ProgramSettings, max_steps, run_program

FAST = ProgramSettings(clouds=False, max_duration_s=120.0)

EXTREME = ["1e308", "-1e308", "1.7976931348623157e308", "nan", "-nan", "inf", "-inf",
           "Infinity", str(2**70), str(-(2**70)), "99999999999999999999999", "1e-300",
           "-1e-300", "5e-324", "0", "-0", "1e4", "-1e4", "10000.000001", "1e5", "0x10", "1_0",
           "", "abc"]
extreme = st.one_of(
    st.sampled_from(EXTREME),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**80), 2**80).map(str),
    st.floats(-MAX_ARGUMENT, MAX_ARGUMENT).map(repr),
)
ordinary = st.one_of(  # values that reach deeper into the runner
    st.floats(-3, 3).map(lambda x: f"{x:.6g}"),
    st.sampled_from(["0", "1", "-1", "2", "0.5", "1e-300", "-0"]),
)
number = st.one_of(extreme, ordinary)
suffix = st.sampled_from(["", "VC", "Line", "Aligned", "Plate"])
connector = st.sampled_from(["C0X", "C3X", "c1y", "C1X", "C9Z", "1e308"])


def _args(n: int) -> st.SearchStrategy[str]:
    """``n`` arguments: ordinary ones, often with one or two extreme ones among them."""
    def spoil(words: list[str], data: st.DataObject) -> str:
        for _ in range(data.draw(st.integers(0, 2))):
            if words:
                words[data.draw(st.integers(0, len(words) - 1))] = data.draw(extreme)
        return " ".join(words)
    return st.builds(spoil, st.lists(ordinary, min_size=n, max_size=n), st.data())


instruction = st.one_of(
    st.builds(lambda a: f"step {a}", number),
    st.builds(lambda a: f"step {a}", st.integers(0, 2**70).map(str)),
    st.builds(lambda k, m, c: f"{k} {m} {c}", st.sampled_from(["lock", "unlock"]),
              st.sampled_from(["0", "1", "2", "1e308", "nan"]), connector),
    st.builds(lambda bw, s, a: f"move{bw}{s} {a}", st.sampled_from(["", "bw"]), suffix,
              _args(6)),
    st.builds(lambda bw, s, a: f"reach{bw}{s} {a}", st.sampled_from(["", "bw"]), suffix,
              _args(7)),
    st.builds(lambda a: f"plate {a}", st.one_of(_args(3), _args(4))),
    st.sampled_from(["grab", "release"]),
    st.builds(lambda k, a: f"{k} {a}", st.sampled_from(["move", "reach", "plate", "step"]),
              st.integers(0, 9).flatmap(_args)),  # wrong argument counts
)
program = st.lists(instruction, min_size=1, max_size=4).map("\n".join)


def check_outcome(text: str, run_settings: ProgramSettings) -> None:
    """Parse and run ``text``: it succeeds or raises a ProgramError naming one of its lines."""
    n_lines = len(text.splitlines())
    stage = "parse"
    try:
        program = parse_program(text)
        stage = "run"
        run_program(program, "SRS", run_settings)
        event("ran")
    except ProgramError as exc:
        event(f"{stage} error")
        assert 1 <= exc.line <= n_lines, (text, str(exc))
        assert str(exc).startswith(f"line {exc.line}: "), str(exc)
        assert "expect" in str(exc), str(exc)  # says what was expected


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(program)
def test_extreme_numbers_run_or_name_their_line(text: str) -> None:
    check_outcome(text, FAST)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(instruction, min_size=1, max_size=2).map("\n".join))
def test_extreme_numbers_with_clouds(text: str) -> None:
    check_outcome(text, ProgramSettings(max_duration_s=60.0))


@pytest.mark.parametrize("line", [
    "plate 0 0 0 1e308", "reachLine 1 0 0 0 0 -1 1e308", "reach 1e308 0 0 0 0 -1 0",
    "move 1e308 0 0 0 0 0", "movebwVC 0 0 1e20 0 0 0", "plate 1e20 0 0", "reach 1 0 0 1e308 0 0 0",
    f"move {MAX_ARGUMENT * 1.0001} 0 0 0 0 0", "reach 0 0 nan 0 0 -1 0",
])
def test_huge_numbers_are_refused_naming_the_argument(line: str) -> None:
    with pytest.raises(ProgramError, match=r"^line 2: .*argument \d: expected a .*number"):
        parse_program("step 1\n" + line)


@pytest.mark.parametrize("n", ["1000000000", "99999999999999999999999", "2000000", "1e10"])
def test_a_step_past_max_duration_is_refused_before_allocating(n: str) -> None:
    s = ProgramSettings(max_duration_s=600.0)
    assert max_steps(s) == 37500
    tracemalloc.start()
    try:
        with pytest.raises(ProgramError, match=re.escape(
                f"line 3: step expects at most 37500 time steps (max_duration_s=600 s of "
                f"16 ms), got {n}")):
            run_program(parse_program(f"move 0 0 1 1 0 0\nstep 1\nstep {n}\n"), "SRS", s)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 50e6  # nothing of the 2e6 (or more) time steps was allocated


def test_the_longest_step_runs() -> None:
    s = ProgramSettings(max_duration_s=1.6)
    r = run_program(parse_program(f"step {max_steps(s)}\n"), "SRS", s)
    assert r.ok and r.duration_s == pytest.approx(1.6)
    with pytest.raises(ProgramError, match="line 1: step expects at most 100 time steps"):
        run_program(parse_program(f"step {max_steps(s) + 1}\n"), "SRS", s)


def test_a_move_the_servos_cannot_end_in_time_is_refused() -> None:
    # 200 S units = 200·2π/3 rad at 2π/3 rad/s: at least 200 s, past the motion law's 120 s.
    with pytest.raises(ProgramError, match=r"^line 2: move 200 0 0 0 0 0: expected a move the "
                       r"servos can end within max_duration=120 s, got one that needs at "
                       r"least 200 s"):
        run_program(parse_program("step 1\nmove 200 0 0 0 0 0\n"), "SRS", FAST)
    # Just within the servos' speed, the motion law's own bound (its P-law tail) names the line.
    with pytest.raises(ProgramError, match=r"^line 1: move 119.9 0 0 0 0 0: move: expected "
                       r"to end within max_duration=120.0 s"):
        run_program(parse_program("move 119.9 0 0 0 0 0\n"), "SRS", FAST)
