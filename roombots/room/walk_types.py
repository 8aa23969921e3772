"""The values of the walk planner (issue 14): statuses, settings, start and goal, steps,
results, and the docking tolerances (:mod:`roombots.room.walk`)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Final

import numpy as np

from roombots import model
from roombots.model.constants import FloatArray, IntArray
from roombots.room.footholds import (
    Fixed,
    Foothold,
    Site,
    check_site,
)
from roombots.room.placement import Placement

POSITION_TOLERANCE: Final = 0.003
"""A lock's connector origin within this of its site origin (m): the docking tolerance."""
ANGLE_TOLERANCE: Final = 0.05
"""... and its frame within this angle of the site frame (rad)."""
FREE_CONNECTOR: Final = {Fixed.C0X: model.END_CONNECTOR_INDEX,
                         Fixed.C3X: model.ROOT_CONNECTOR_INDEX}
"""Index (0..19) of the free connector for each fixed end."""
_MODULE_OF: Final = {Fixed.C0X: 0, Fixed.C3X: 1}


class WalkStatus(enum.StrEnum):
    """Outcome of a walk query."""

    FOUND = "found"
    NO_PATH = "no_path"
    INVALID_START = "invalid_start"
    """The start is not a foothold of the room at a free milestone (``reason`` says why)."""
    INVALID_GOAL = "invalid_goal"
    LIMIT_REACHED = "limit_reached"
    """``max_expansions`` or ``max_ms`` stopped the search before it could decide."""
    COST_LIMIT = "cost_limit"
    """No walk costs less than ``WalkSettings.max_cost_s`` (a costlier one may exist): the
    search pruned every state whose lower bound reached it, and ran out of the others."""


@dataclass(frozen=True)
class WalkSettings:
    """Parameters of the walk planner (defaults beside them)."""

    max_expansions: int = 100_000
    """Bound on (foothold, milestone) states expanded."""
    max_ms: float = 10_000.0
    """Bound on the wall time of the search (ms)."""
    max_cost_s: float = math.inf
    """Only walks cheaper than this (search cost, s) are wanted: a state whose lower bound
    reaches it is pruned, so a search for a short walk stays local even when a long detour
    exists (the fleet's detour test); none found: ``cost_limit``, not ``no_path``."""
    approach: bool = True
    """Dock with the approach of report 2.3 (``moveVC``) where it is free in the room."""
    verify: bool = True
    """Re-verify every step in the room before returning (a failure is a bug: it raises)."""
    weights: tuple[float, ...] = (1.0, 3.0, 8.0)
    """The search runs in phases: A* with these heuristic weights in turn (key g + w·h; 1.0
    is optimal, w > 1 finds a walk within w times the least cost, ``optimal`` False), each
    going on (``resume_phases``) when the one before stops at its ..."""
    phase_expansions: tuple[int, ...] = (200, 300)
    """... budget of states; the last phase has what is left of ``max_expansions``. Both
    are short: where ``g + 3h`` has not reached the goal in 300 states it usually spends
    thousands more (one 32 x 32 x 16 walk: 3,000 states, 1.6 s) while ``g + 8h`` finds the
    same walk in a few hundred; and the long walks of a large room never prove optimal
    within the first phase (the 32 x 32 x 16 room: CPU p99 1.3 s with 400, 0.83 s with 200;
    the 5 x 5 x 4 wall room proves 35 of 42 walks optimal with 200, 38 with 400;
    docs/results/walk.md, round 3)."""
    resume_phases: bool = True
    """A phase goes on from where the one before stopped (its open states re-keyed with the
    new weight, its expanded states kept unless a cheaper path reopens them: ARA*'s reuse;
    the weighted bound holds all the same); ``False``: each phase starts again from the
    start state (as before round 3; in the 32 x 32 x 16 benchmark the walks found then cost
    ~2 % more on average)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.max_expansions, int) and self.max_expansions >= 1):
            raise ValueError(f"max_expansions: expected an integer >= 1, got "
                             f"{self.max_expansions!r}")
        if not (math.isfinite(self.max_ms) and self.max_ms > 0):
            raise ValueError(f"max_ms: expected a finite number > 0, got {self.max_ms!r}")
        if not (self.max_cost_s > 0):  # inf allowed; nan and <= 0 not
            raise ValueError(f"max_cost_s: expected a number > 0 (or inf), got "
                             f"{self.max_cost_s!r}")
        if not self.weights or not all(math.isfinite(w) and w >= 1.0 for w in self.weights):
            raise ValueError(f"weights: expected finite numbers >= 1, got {self.weights!r}")
        if len(self.phase_expansions) < len(self.weights) - 1 or any(
                n < 1 for n in self.phase_expansions):
            raise ValueError(f"phase_expansions: expected {len(self.weights) - 1} budgets "
                             f">= 1, got {self.phase_expansions!r}")


DEFAULT_WALK = WalkSettings()
FAST_WALK: Final = WalkSettings(phase_expansions=(50, 300))
"""Optimal A* for 50 states only, then the weighted phases: the weighted phase finds most
walks in a few dozen states where proving the least cost of a long walk takes hundreds, so
most walks come several times faster, fewer proved optimal (within 3x of the least cost,
or 8x after 350 states; the default's: 200, 500). The fleet plans with it."""


@dataclass(frozen=True)
class WalkStart:
    """Where a walk starts: ``fixed`` locked on ``site`` (7 integers) at joints ``q_rad`` (6,)
    (a milestone, forward servo order)."""

    fixed: Fixed
    site: Site
    q_rad: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed", Fixed.parse(self.fixed, "start.fixed"))
        object.__setattr__(self, "site", check_site(self.site, "start.site"))
        q = np.asarray(self.q_rad, dtype=np.float64)
        if q.shape != (6,) or not np.isfinite(q).all():
            raise ValueError(f"start.q: expected 6 finite numbers, got {q.tolist()}")
        object.__setattr__(self, "q_rad", q)

    @property
    def foothold(self) -> Foothold:
        return Foothold(self.fixed, self.site)


@dataclass(frozen=True)
class WalkGoal:
    """Where a walk ends: a connector locked on ``site`` (6 integers: any roll; 7: that roll);
    ``fixed``: which end (``None``: either); ``q_rad``: the final joint vector (6,), or
    ``None`` (any)."""

    site: tuple[int, ...]
    fixed: Fixed | None = None
    q_rad: FloatArray | None = None

    def __post_init__(self) -> None:
        s = self.site
        n = len(s) if isinstance(s, list | tuple | np.ndarray) else 0
        object.__setattr__(self, "site", check_site(s, "goal.site", roll=n == 7))
        if self.fixed is not None:
            object.__setattr__(self, "fixed", Fixed.parse(self.fixed, "goal.fixed"))
        if self.q_rad is not None:
            q = np.asarray(self.q_rad, dtype=np.float64)
            if q.shape != (6,) or not np.isfinite(q).all():
                raise ValueError(f"goal.q: expected 6 finite numbers, got {q.tolist()}")
            object.__setattr__(self, "q_rad", q)

    def matches_site(self, site: tuple[int, ...]) -> bool:
        """Whether a site (7) is the goal site (roll ignored unless the goal gives one)."""
        return tuple(site[:len(self.site)]) == tuple(self.site)


@dataclass(frozen=True)
class MoveStep:
    """A move with ``fixed`` held on ``site``.

    Attributes:
        q_path: joint vectors (rad, forward servo order), shape (K, 6): the current joints
            first, then one roadmap edge (or approach segment) apart.
        q_move: the same in move units, shape (K, 6).
        cloud: the room boxes it sweeps, shape (C, 3), sorted.
        duration_s: its time under the motion law.
        approach: ``none`` (no lock follows), ``vc`` / ``direct`` (the approach of report
            2.3 by the rule of 2.4), or ``direct_fallback`` (the approach would not be free
            in the room or could not be planned: the roadmap's direct last edge).
        edge_ids: the roadmap edges (cloud frame) of its direct part.
    """

    fixed: Fixed
    site: Site
    q_path: FloatArray
    q_move: FloatArray
    cloud: IntArray
    duration_s: float
    approach: str
    edge_ids: IntArray
    kind: str = "move"


@dataclass(frozen=True)
class LockStep:
    """The free end ``connector`` locks on ``site`` (7)."""

    connector: Fixed
    site: Site
    kind: str = "lock"


@dataclass(frozen=True)
class UnlockStep:
    """``connector`` unlocks (the other end is locked): it becomes the free end."""

    connector: Fixed
    kind: str = "unlock"


WalkStep = MoveStep | LockStep | UnlockStep


@dataclass(frozen=True)
class WalkResult:
    """The outcome of one walk query (VAMP-style: a value, never an exception).

    Attributes:
        status: what happened; ``reason``: why (invalid start/goal, limits).
        steps: the walk (empty unless found).
        program: the walk in the instruction language ("" unless found).
        duration_s: executed time of the walk (moves with their approaches, locks, unlocks).
        cost_s: the search cost of the walk (edge durations + LOCK_S per lock/unlock).
        footholds_expanded: (foothold, milestone) states expanded.
        footholds_prepared: distinct footholds whose occupancy was masked.
        clouds_checked: edge clouds ANDed with a foothold occupancy, plus approach clouds.
        elapsed_ms: wall time of the query.
        optimal: ``cost_s`` is proved least (A* with a consistent heuristic).
        verified: every step re-verified in the room.
        start: the start; ``program2world``: the program frame (the start root frame)
            placed in the room.
        final_q_rad: the joints at the end (6,), or ``None``.
    """

    status: WalkStatus
    steps: tuple[WalkStep, ...]
    program: str
    duration_s: float
    cost_s: float
    footholds_expanded: int
    footholds_prepared: int
    clouds_checked: int
    elapsed_ms: float
    optimal: bool
    verified: bool
    reason: str = ""
    start: WalkStart | None = None
    program2world: Placement | None = None
    final_q_rad: FloatArray | None = None
    q_start_rad: FloatArray | None = None
    """The start joints as the program starts from them (whole move units, the walk's
    path[0]): pass it to the runner as ``q_start``."""

    @property
    def found(self) -> bool:
        return self.status is WalkStatus.FOUND

    @property
    def n_locks(self) -> int:
        return sum(isinstance(s, LockStep) for s in self.steps)

    @property
    def n_unlocks(self) -> int:
        return sum(isinstance(s, UnlockStep) for s in self.steps)
