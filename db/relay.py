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
    claimed), ``failed`` / ``cancelled`` (the task ended so). The progress reports do the
    same by themselves (:func:`on_progress`); this is explicit control and a retry."""
    now = world.clock()
    with world._tx() as c:
        world._expire(c, room, now)
        return _advance_tx(world, c, room, task, now)


def _advance_tx(world: World, c: Any, room: str, task: int, now: float,
                auto: bool = False) -> dict[str, Any]:
    """:func:`advance` inside the caller's write transaction ``c``. ``auto``: called by a
    progress report (a ``wait`` is then an event of the stream when a leg just ended)."""
    t = _task(c, room, task)
    legs, plans, k = t["legs"], t["plans"], t["leg"]
    out: dict[str, Any] = {"task": task, "leg": k, "robot": None, "reservation": None,
                           "plan": None, "waiting_for": [], "reason": ""}
    if t["state"] == "done":
        return {**out, "status": "done", "leg": len(legs)}
    if t["state"] in ("failed", "cancelled"):
        return {**out, "status": t["state"], "reason": f"the task is {t['state']}"}
    ended = False
    if plans[k] is not None:
        if not _leg_done(c, plans[k]):
            return {**out, "status": "running", "robot": legs[k]["robot"],
                    "plan": plans[k], "reason": f"leg {k} (robot {legs[k]['robot']}) is "
                    "not done: report its steps"}
        k += 1
        ended = True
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
    wait: dict[str, Any] | None = None
    wanted = set(me.boxes)
    for st in leg["steps"]:
        wanted.update(st["boxes"])
        wanted.update(st["after"]["boxes"])
    if me.state != "idle":
        wait = {**out, "status": "wait", "waiting_for": [rid],
                "reason": f"robot {rid} is {me.state}: it must be idle to start its leg"}
    else:
        plates = {p: b for p, b in snap.lying_plates().items() if p != pid}
        hit = conflicts(frozenset(wanted), rid, snap.holdings(), plates)
        if hit["reserved"] or hit["current"] or hit["plates"]:
            wait = {**out, "status": "wait", "waiting_for": sorted(
                set(hit["reserved"]) | set(hit["current"])), "reason": (
                f"leg {k}'s boxes are held: reservations of {hit['reserved']}, robots "
                f"{hit['current']} standing, plates {hit['plates']}")}
    if wait is not None:
        if ended or not auto:
            world._event(c, room, "relay", rid, {"task": task, "leg": k, "robot": rid,
                                                 "state": "wait",
                                                 "waiting_for": wait["waiting_for"]}, now)
        return wait
    row = c.execute("SELECT boxes, state FROM plates WHERE id=?", (pid,)).fetchone()
    if row[1] != "lying":
        why = f"plate: {pid} is {row[1]}, expected lying for leg {k}"
        if not auto:
            raise Conflict(why)
        return {**out, "status": "wait", "reason": why}  # never refuse a progress report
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
                                         "plan": ans.plan, "state": "granted",
                                         "auto": auto}, now)
    return {**out, "status": "granted", "reservation": ans.reservation, "plan": ans.plan}


def _end(world: World, c: Any, room: str, task: int, t: dict[str, Any], state: str,
         now: float, why: str) -> dict[str, Any]:
    """End a running task as ``state`` (``failed`` | ``cancelled``) in transaction ``c``:
    the plate's claim is released if it lies; a plate carried by a robot stays with it."""
    pid = t["plate"]
    c.execute("UPDATE relay_tasks SET state=? WHERE id=?", (state, task))
    row = c.execute("SELECT boxes, state, carrier FROM plates WHERE id=?", (pid,)).fetchone()
    holder = None
    if row[1] == "lying":
        if row[2] is not None:
            c.execute("UPDATE plates SET carrier=NULL WHERE id=?", (pid,))
            world._event(c, room, "plate", None, {"plate": pid, "plate_boxes": json.loads(
                row[0]), "state": "lying", "carrier": None}, now)
        plate = f"plate {pid} lies, no longer claimed"
    else:
        holder = None if row[2] is None else int(row[2])
        plate = f"plate {pid} is {row[1]} by robot {holder}: it stays with that robot"
    world._event(c, room, "relay", holder, {"task": task, "state": state, "plate": pid,
                                            "leg": t["leg"], "carrier": holder,
                                            "reason": f"{why}; {plate}"}, now)
    return {"task": task, "state": state, "plate": pid, "leg": t["leg"], "carrier": holder,
            "reason": f"{why}; {plate}"}


def cancel(world: World, room: str, task: int) -> dict[str, Any]:
    """Admin: end a running task ``cancelled`` (one write transaction). The leg in progress
    gives way like a deadlock's victim (``World._yield``: its reservation cut to where its
    robot stands and the step it may be executing, which it still reports); a leg granted and
    not started is released whole. The plate's claim is released if it lies; if a robot
    carries it, it stays with that robot (``carrier``). :class:`Conflict` if the task is
    no longer running."""
    now = world.clock()
    with world._tx() as c:
        world._expire(c, room, now)
        t = _task(c, room, task)
        if t["state"] != "running":
            raise Conflict(f"task: {task} is {t['state']}, expected running")
        k, plans = t["leg"], t["plans"]
        if k < len(plans) and plans[k] is not None and not _leg_done(c, plans[k]):
            rid = int(t["legs"][k]["robot"])
            row = c.execute("SELECT next_step, first_step, state FROM reservations WHERE "
                            "plan=? ORDER BY id DESC LIMIT 1", (plans[k],)).fetchone()
            if row is not None and row[2] == "active":
                snap = world._snapshot(c, room, now)
                if int(row[0]) == int(row[1]):  # not started: nothing swept yet
                    world._release_all(c, room, rid, now)
                    c.execute("UPDATE robots SET state='idle' WHERE id=?", (rid,))
                else:
                    world._yield(c, snap, rid, now)
        return _end(world, c, room, task, t, "cancelled", now, "cancelled by an admin")


def on_progress(world: World, c: Any, room: str, robot: int, step: int, status: str,
                now: float) -> None:
    """The relay hook of :meth:`World.progress` (in its write transaction): a leg's last step
    done grants the next leg (or records that it waits); any robot's progress retries the
    running tasks whose next leg waits; a ``failed`` step of a leg in progress fails its
    task (its reservation stays as the walk's rule says: what it swept stays reserved)."""
    rows = c.execute("SELECT id FROM relay_tasks WHERE room=? AND state='running' ORDER BY id",
                     (room,)).fetchall()
    for (tid,) in rows:
        t = _task(c, room, int(tid))
        k, plans, legs = t["leg"], t["plans"], t["legs"]
        if k >= len(legs):
            continue
        if status == "failed":
            if plans[k] is not None and int(legs[k]["robot"]) == robot and not _leg_done(
                    c, plans[k]):
                _end(world, c, room, int(tid), t, "failed", now,
                     f"leg {k}: robot {robot} reported step {step} failed")
            continue
        _advance_tx(world, c, room, int(tid), now, auto=True)


if on_progress not in World.progress_hooks:  # once, even if the module is reloaded
    World.progress_hooks.append(on_progress)


__all__ = ["advance", "cancel", "create_task", "on_progress", "plate_pose", "running_task",
           "task_view"]
