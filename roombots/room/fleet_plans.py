"""Walk queries kept between a fleet's walk requests (issue 15): bounded requests.

A robot asks the supervisor before it moves and waits for the answer; the supervisor answers
every walk request within ``FleetSettings.request_ms`` of planning. A walk the first search
(:func:`roombots.room.fleet.propose`: around plates and robots that will not move by
themselves) cannot decide in that time is planned over several requests: the answer is
``planning`` with ``retry_after_ms`` (stay where you are, ask again), and the query
(:class:`~roombots.room.walk.WalkQuery`, the same search) goes on at the robot's next request
with the same inputs, here. A decided query keeps its answer for a request with the same
inputs (a robot asking again after a ``wait``: its first search is the same one).

Kept per process (one :class:`FleetPlans` per server worker, in memory): it is a cache of
work, never a decision. A request answered by the other worker plans there from the start;
grants are decided in the world database's write transaction as before.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Final

from roombots.room.room import Room
from roombots.room.walk import WalkQuery

DEFAULT_REQUEST_MS: Final = 25.0
"""The supervisor's planning time per walk request by default (ms; the server's
``ROOMBOTS_FLEET_REQUEST_MS``)."""

PLANS_KEPT: Final = 128
"""Queries kept per process (LRU): the undecided ones hold their search (about 0.1-20 MB:
the footholds they prepared), the decided ones their answer only."""


@dataclass(eq=False)
class PlanJob:
    """One kept query: the room it plans in (a hit must be in the very same room object),
    the query, what its caller made it for (``tag``: the static boxes it plans around),
    and a lock (one request runs it at a time)."""

    room: Room
    query: WalkQuery
    tag: Hashable = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    spent_ms: float = 0.0
    """Planning time its caller counted against a budget (over the queries it replaced)."""


class FleetPlans:
    """The walk queries of one process's fleet requests, by their inputs (LRU,
    ``size``). Thread-safe (a server worker answers requests in threads)."""

    def __init__(self, size: int = PLANS_KEPT) -> None:
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise ValueError(f"size: expected an integer >= 1, got {size!r}")
        self.size = size
        self._jobs: OrderedDict[Hashable, PlanJob] = OrderedDict()
        self._lock = threading.Lock()
        self.created = 0
        """Queries started (a key not kept)."""
        self.reused = 0
        """Requests served by a kept query (going on with it, or its answer)."""

    def job(self, key: Hashable, room: Room, make: Callable[[], WalkQuery],
            tag: Hashable = None) -> PlanJob:
        """The kept query of ``key`` in ``room``, or a new one from ``make()`` (kept, with
        ``tag``)."""
        with self._lock:
            hit = self._jobs.get(key)
            if hit is not None and hit.room is room:
                self._jobs.move_to_end(key)
                self.reused += 1
                return hit
        return self.replace(key, room, make, tag)

    def replace(self, key: Hashable, room: Room, make: Callable[[], WalkQuery],
                tag: Hashable = None) -> PlanJob:
        """A new query from ``make()`` kept for ``key`` (in place of the one kept)."""
        job = PlanJob(room, make(), tag)  # outside the lock: the set-up plans (ms)
        with self._lock:
            self._jobs[key] = job
            self._jobs.move_to_end(key)
            self.created += 1
            while len(self._jobs) > self.size:
                self._jobs.popitem(last=False)
        return job

    def drop(self, key: Hashable) -> None:
        """Forget ``key``'s query (its answer must not serve the next request)."""
        with self._lock:
            self._jobs.pop(key, None)

    def __len__(self) -> int:
        return len(self._jobs)


__all__ = ["DEFAULT_REQUEST_MS", "PLANS_KEPT", "FleetPlans", "PlanJob"]
