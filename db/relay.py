"""Relay tasks in the world database (issue 15, ``roombots.room.relay`` plans them).

A task is the chain's legs (each robot's steps, JSON like a walk plan's) and the plan of each
granted leg. Legs run one after the other: :func:`advance` grants the next leg once the one
before is done, in **one write transaction** (``BEGIN IMMEDIATE``), with the same check as a
walk's grant (:func:`roombots.room.reservations.conflicts` against every other robot's
reservation and current boxes and the other lying plates) and the same grant
(``World._grant``: a plan, a reservation with a lease, events). The relayed plate is claimed
by the leg's robot (``carrier``) in that transaction: it is no obstacle to that robot's
reservation (the event-log replay allows a robot's reservation over the plate it carries).
The grab and release steps of a leg change the plate in the progress report's transaction
(``World._plate_step``).
"""

from __future__ import annotations

import json
from typing import Any

from db.world import Conflict, NotFound, Proposal, World
from roombots.room.reservations import conflicts


def plate_pose(world: World, room: str, plate: int) -> tuple[dict[str, Any] | None, str,
                                                             frozenset[int]]:
    """(pose or None, state, boxes) of a plate of ``room``; :class:`NotFound` if none."""
    with world._read() as c:
        row = c.execute("SELECT p.state, p.boxes, q.pose FROM plates p LEFT JOIN plate_poses q "
                        "ON q.plate = p.id WHERE p.id=? AND p.room=?", (plate, room)).fetchone()
    if row is None:
        raise NotFound(f"plate: no plate {plate} in room {room!r}")
    return (json.loads(row[2]) if row[2] else None), row[0], frozenset(json.loads(row[1]))


def running_task(world: World, room: str, plate: int) -> int | None:
    """The running relay task of ``plate``, if any."""
    with world._read() as c:
        row = c.execute("SELECT id FROM relay_tasks WHERE room=? AND plate=? AND "
                        "state='running'", (room, plate)).fetchone()
    return None if row is None else int(row[0])


def create_task(world: World, room: str, plate: int, target: dict[str, Any],
                legs: list[dict[str, Any]]) -> int:
    """A new relay task (legs: ``{robot, pick, put, steps}``); one event ``relay``."""
    now = world.clock()
    with world._tx() as c:
        world._room_row(c, room)
        busy = c.execute("SELECT id FROM relay_tasks WHERE room=? AND plate=? AND "
                         "state='running'", (room, plate)).fetchone()
        if busy is not None:
            raise Conflict(f"plate: {plate} is already being relayed (task {busy[0]})")
        cur = c.execute("INSERT INTO relay_tasks (room, plate, target, legs, plans, leg, state, "
                        "created) VALUES (?, ?, ?, ?, ?, 0, 'running', ?)",
                        (room, plate, json.dumps(target), json.dumps(legs),
                         json.dumps([None] * len(legs)), now))
        tid = int(cur.lastrowid or 0)
        world._event(c, room, "relay", None, {"task": tid, "plate": plate, "state": "running",
                                              "chain": [leg["robot"] for leg in legs]}, now)
    return tid


def _task(c: Any, room: str, task: int) -> dict[str, Any]:
    row = c.execute("SELECT plate, target, legs, plans, leg, state FROM relay_tasks WHERE id=? "
                    "AND room=?", (task, room)).fetchone()
    if row is None:
        raise NotFound(f"task: no relay task {task} in room {room!r}")
    return {"plate": int(row[0]), "target": json.loads(row[1]), "legs": json.loads(row[2]),
            "plans": json.loads(row[3]), "leg": int(row[4]), "state": row[5]}


def _leg_done(c: Any, plan: int) -> bool:
    row = c.execute("SELECT state, next_step, last_step FROM reservations WHERE plan=? ORDER BY "
                    "id DESC LIMIT 1", (plan,)).fetchone()
    return row is not None and row[0] == "released" and int(row[1]) >= int(row[2])


def task_view(world: World, room: str, task: int) -> dict[str, Any]:
    """The task's state: ``{task, plate, state, leg, chain, plans, target}``."""
    with world._read() as c:
        t = _task(c, room, task)
    return {"task": task, "plate": t["plate"], "state": t["state"], "leg": t["leg"],
            "chain": [leg["robot"] for leg in t["legs"]], "plans": t["plans"],
            "target": t["target"]}


def advance(world: World, room: str, task: int) -> dict[str, Any]:
    """Move the task on: ``running`` (the current leg's plan is not done), ``granted`` (the
    next leg reserved: ``reservation``, ``plan``), ``wait`` (its boxes are held by
    ``waiting_for``), ``done`` (the last leg is done: the plate lies at the target, no longer
    claimed)."""
    now = world.clock()
    with world._tx() as c:
        world._expire(c, room, now)
        t = _task(c, room, task)
        legs, plans, k = t["legs"], t["plans"], t["leg"]
        out: dict[str, Any] = {"task": task, "leg": k, "robot": None, "reservation": None,
                               "plan": None, "waiting_for": [], "reason": ""}
        if t["state"] == "done":
            return {**out, "status": "done", "leg": len(legs)}
        if plans[k] is not None:
            if not _leg_done(c, plans[k]):
                return {**out, "status": "running", "robot": legs[k]["robot"],
                        "plan": plans[k], "reason": f"leg {k} (robot {legs[k]['robot']}) is "
                        "not done: report its steps"}
            k += 1
            c.execute("UPDATE relay_tasks SET leg=? WHERE id=?", (k, task))
            out["leg"] = k
        pid = t["plate"]
        if k >= len(legs):
            c.execute("UPDATE relay_tasks SET state='done' WHERE id=?", (task,))
            row = c.execute("SELECT boxes FROM plates WHERE id=?", (pid,)).fetchone()
            c.execute("UPDATE plates SET carrier=NULL, state='lying' WHERE id=?", (pid,))
            world._event(c, room, "plate", None, {"plate": pid, "plate_boxes": json.loads(
                row[0]), "state": "lying", "carrier": None}, now)
            world._event(c, room, "relay", None, {"task": task, "state": "done",
                                                  "plate": pid}, now)
            return {**out, "status": "done"}
        snap = world._snapshot(c, room, now)
        leg = legs[k]
        rid = int(leg["robot"])
        me = snap.robot(rid)
        out["robot"] = rid
        if me.state != "idle":
            return {**out, "status": "wait", "waiting_for": [rid],
                    "reason": f"robot {rid} is {me.state}: it must be idle to start its leg"}
        wanted = set(me.boxes)
        for st in leg["steps"]:
            wanted.update(st["boxes"])
            wanted.update(st["after"]["boxes"])
        plates = {p: b for p, b in snap.lying_plates().items() if p != pid}
        hit = conflicts(frozenset(wanted), rid, snap.holdings(), plates)
        if hit["reserved"] or hit["current"] or hit["plates"]:
            return {**out, "status": "wait", "waiting_for": sorted(
                set(hit["reserved"]) | set(hit["current"])), "reason": (
                f"leg {k}'s boxes are held: reservations of {hit['reserved']}, robots "
                f"{hit['current']} standing, plates {hit['plates']}")}
        row = c.execute("SELECT boxes, state FROM plates WHERE id=?", (pid,)).fetchone()
        if row[1] != "lying":
            raise Conflict(f"plate: {pid} is {row[1]}, expected lying for leg {k}")
        c.execute("UPDATE plates SET carrier=? WHERE id=?", (rid, pid))
        world._event(c, room, "plate", rid, {"plate": pid, "plate_boxes": json.loads(row[0]),
                                             "state": "lying", "carrier": rid}, now)
        prop = Proposal("found", tuple(leg["steps"]))
        ans = world._grant(c, snap, me, {"relay": task, "leg": k}, prop, len(leg["steps"]),
                           wanted, 0, now)
        plans[k] = ans.plan
        c.execute("UPDATE relay_tasks SET plans=?, leg=? WHERE id=?",
                  (json.dumps(plans), k, task))
        world._event(c, room, "relay", rid, {"task": task, "leg": k, "robot": rid,
                                             "plan": ans.plan, "state": "granted"}, now)
        return {**out, "status": "granted", "reservation": ans.reservation, "plan": ans.plan}


__all__ = ["advance", "create_task", "plate_pose", "running_task", "task_view"]
