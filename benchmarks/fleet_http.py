"""The fleet benchmark's HTTP part (issue 15), used by ``benchmarks/fleet.py``.

A real ``roombots serve --workers N --world <temporary file>`` on 127.0.0.1 (started and
stopped here, as its own process group so that SIGKILL reaches the pool and its workers), one
client thread per robot with its own bearer token, each walking its robot to random goal sites
and reporting every step done at its simulated time (an accelerated clock: a step of d
simulated seconds is reported d / accel real seconds after the previous answer).

Optionally the server is SIGKILLed at a random moment under load and restarted on the same
world file; the clients retry what was in flight (a connection error is an unacknowledged
request) and go on.

Checks, all from outside the grant code:

- the event log of the world file replayed by ``roombots.room.reservations.replay_events``
  (no two robots' reservations share a box, none meets another robot's boxes or a plate) and
  a second, smaller replay here that counts grants and double grants;
- nothing acknowledged is lost: every acknowledged grant and step report is in the event log,
  and at the end every robot stands where its client believes it does (the pose after its
  last acknowledged step, computed by the client from the walk's steps);
- no half-granted plan, read with plain ``sqlite3`` after the kill and at the end: every
  reservation that holds boxes points at an existing plan of its own robot, its steps are
  within the plan, and its robot's ``plan`` is that plan.
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from roombots import model
from roombots.room.reservations import replay_events

ROOT = Path(__file__).resolve().parents[1]
ADMIN = "bench-admin"
OTHER = {"C0X": "C3X", "C3X": "C0X"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def step_time(step: dict[str, Any]) -> float:
    """Simulated seconds of a walk step (a move's duration; a lock or an unlock LOCK_S)."""
    return float(step["duration_s"]) if step["kind"] == "move" else model.LOCK_S


class Server:
    """``roombots serve`` in its own process group on 127.0.0.1 (this process started it and
    is the only one that stops or kills it)."""

    def __init__(self, db: Path, world: Path, port: int, workers: int, lease_s: float,
                 walk_ms: float, request_ms: float | None = None) -> None:
        self.db, self.world, self.port, self.workers = db, world, port, workers
        self.env = {**os.environ, "ROOMBOTS_TOKEN": ADMIN, "ROOMBOTS_LEASE_S": str(lease_s),
                    "ROOMBOTS_ROOM_WALK_MS": str(walk_ms), "ROOMBOTS_PRELOAD": "true"}
        if request_ms is not None:  # else the server's default
            self.env["ROOMBOTS_FLEET_REQUEST_MS"] = str(request_ms)
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = f"http://127.0.0.1:{port}"
        self.log = world.with_suffix(".serve.log")

    def start(self, timeout_s: float = 240.0) -> float:
        """Start and wait until it answers; returns the seconds that took."""
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "cli", "serve", "--db", str(self.db), "--world",
               str(self.world), "--host", "127.0.0.1", "--port", str(self.port), "--workers",
               str(self.workers), "--no-viewer"]
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(cmd, env=self.env, cwd=ROOT, stdout=log, stderr=log,
                                         start_new_session=True)
        while time.monotonic() - t0 < timeout_s:
            if self.proc.poll() is not None:
                raise RuntimeError(f"roombots serve exited with {self.proc.returncode} (log "
                                   f"{self.log})")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=2).status_code == 200 \
                        and self._all_workers_answer():
                    return time.monotonic() - t0
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        self.kill()
        raise RuntimeError(f"roombots serve did not answer within {timeout_s} s")

    def _all_workers_answer(self, n: int = 12) -> bool:
        """``n`` fresh connections in a row answered within 1 s (the kernel spreads new
        connections over the workers' sockets: a worker still starting would not answer)."""
        for _ in range(n):
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code != 200:
                    return False
            except httpx.HTTPError:
                return False
        return True

    def kill(self) -> None:
        """SIGKILL the whole process group (the pool and its workers)."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(timeout=30)
        _wait_group_gone(self.proc.pid)

    def stop(self) -> None:
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=30)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            self.kill()
        _wait_group_gone(self.proc.pid)


def _wait_group_gone(pgid: int, timeout_s: float = 30.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@dataclass
class Pose:
    """Where a robot stands, as its client believes it (move units)."""

    fixed: str
    site: list[int]
    q: list[float]

    def after(self, steps: list[dict[str, Any]], upto: int) -> Pose:
        """The pose after steps ``0..upto`` of a walk that starts here."""
        fixed, q = self.fixed, list(self.q)
        locked = {fixed: list(self.site)}
        for st in steps[:upto + 1]:
            if st["kind"] == "move":
                q = [float(v) for v in st["path"][-1]]
            elif st["kind"] == "lock":
                locked[st["connector"]] = [int(v) for v in st["site"]]
            else:
                del locked[st["connector"]]
                fixed = OTHER[st["connector"]]
        return Pose(fixed, locked[fixed], q)


@dataclass
class Stats:
    lat: dict[str, list[float]] = field(default_factory=dict)
    status: Counter[str] = field(default_factory=Counter)
    walk_status: Counter[str] = field(default_factory=Counter)
    planning_ms: list[float] = field(default_factory=list)
    decide_ms: list[float] = field(default_factory=list)
    """Per decided walk answer: from the first request of its run of 'planning' answers
    (or from itself) to it, client side (ms)."""
    replans: int = 0
    attempts_failed: int = 0
    """Attempts that met no server (killed, or not back yet)."""
    retried: int = 0
    """Requests that needed more than one attempt."""
    resolved: int = 0
    errors: list[str] = field(default_factory=list)
    arrived: int = 0
    gave_up: int = 0
    acked_grants: list[int] = field(default_factory=list)
    acked_steps: list[tuple[int, int]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, kind: str, ms: float, code: int) -> None:
        with self.lock:
            self.lat.setdefault(kind, []).append(ms)
            self.status[f"{kind} {code}"] += 1


class Run:
    """One HTTP run: the server, the clients, the clock."""

    def __init__(self, server: Server, room: str, accel: float, duration_s: float,
                 goal_sites: np.ndarray, goal_dist: int, seed: int, wait_s: float,
                 max_waits: int) -> None:
        self.server, self.room, self.accel = server, room, accel
        self.duration_s, self.goal_sites, self.goal_dist = duration_s, goal_sites, goal_dist
        self.seed, self.wait_s, self.max_waits = seed, wait_s, max_waits
        self.stats = Stats()
        self.t0 = 0.0
        self.down = threading.Event()  # set while the server is killed and not yet back
        self.deadline_s = duration_s + 900.0  # no client retries past this
        self.windows: list[tuple[float, float]] = []
        """(kill, back) monotonic times of each restart; the last one may be open."""

    def overlaps_restart(self, t0: float, t1: float) -> bool:
        return any(t0 <= b and t1 >= a for a, b in self.windows)

    def stopping(self) -> bool:
        return time.monotonic() - self.t0 >= self.duration_s


class Client(threading.Thread):
    """One robot's client: its token, its belief of where the robot stands."""

    def __init__(self, run: Run, rid: int, token: str, pose: Pose, index: int) -> None:
        super().__init__(name=f"robot-{rid}", daemon=True)
        self.run_, self.rid, self.pose = run, rid, pose
        self.rng = random.Random(run.seed * 1000 + index)
        self.headers = {"Authorization": f"Bearer {token}"}
        self.http = httpx.Client(base_url=run.server.url, timeout=600.0)
        self.base = f"/v1/rooms/{run.room}/robots/{rid}"
        self.fails = 0

    # --- HTTP with retries over a killed server ----------------------------------------

    def call(self, kind: str, method: str, path: str, body: Any = None) -> httpx.Response:
        """The answer of one request; a connection error (the server was killed with it in
        flight, or is not back yet) is retried until an answer comes. Its latency counts
        from the first attempt; one that overlaps a restart is kept apart."""
        r = self.run_
        t_first = time.monotonic()
        retried = False
        while True:
            t = time.perf_counter()
            try:
                resp = self.http.request(method, path, json=body, headers=self.headers)
            except httpx.TransportError:
                with r.stats.lock:
                    r.stats.attempts_failed += 1
                    r.stats.retried += 0 if retried else 1
                retried = True
                if time.monotonic() - r.t0 > r.deadline_s:
                    raise RuntimeError(f"robot {self.rid}: the server did not come back"
                                       ) from None
                time.sleep(0.25)
                continue
            ms = (time.perf_counter() - t) * 1e3
            across = retried or r.overlaps_restart(t_first, time.monotonic())
            r.stats.add(kind + (" across a restart" if across else ""),
                        (time.monotonic() - t_first) * 1e3 if across else ms,
                        resp.status_code)
            if resp.status_code >= 500:
                self.error(f"{kind} {path}: {resp.status_code} {resp.text[:200]}")
            return resp

    def error(self, text: str) -> None:
        with self.run_.stats.lock:
            self.run_.stats.errors.append(f"robot {self.rid}: {text}")

    # --- the robot's life --------------------------------------------------------------

    def run(self) -> None:
        try:
            while not self.run_.stopping():
                goal = self.pick_goal()
                if goal is None:
                    return
                self.walk_to(goal)
        except Exception as exc:
            self.error(f"client stopped: {type(exc).__name__}: {exc}")
        finally:
            self.http.close()

    def pick_goal(self) -> list[int] | None:
        s = self.pose.site
        cand = [g for g in self.run_.goal_sites.tolist()
                if 0 < abs(g[0] - s[0]) + abs(g[1] - s[1]) <= self.run_.goal_dist]
        return self.rng.choice(cand) if cand else None

    def sleep_sim(self, sim_s: float) -> None:
        time.sleep(sim_s / self.run_.accel)

    def walk_to(self, goal: list[int]) -> None:
        st = self.run_.stats
        waits = 0
        t_dec: float | None = None
        while True:
            t_req = time.perf_counter()
            t_dec = t_req if t_dec is None else t_dec
            resp = self.call("walk", "POST", f"{self.base}/walk", {"goal": {"site": goal}})
            if resp.status_code != 200:
                self.error(f"walk: {resp.status_code} {resp.text[:200]}")
                self.sleep_sim(self.run_.wait_s)
                return
            ans = resp.json()
            with st.lock:
                st.walk_status[ans["status"]] += 1
                st.replans += int(ans["replans"])
                if ans.get("planning_ms") is not None:
                    st.planning_ms.append(float(ans["planning_ms"]))
            if ans["status"] == "planning":  # the same request, planned further: ask again
                if self.run_.stopping():
                    return
                time.sleep(float(ans["retry_after_ms"]) / 1e3)  # real time: planning time
                continue
            with st.lock:
                st.decide_ms.append((time.perf_counter() - t_dec) * 1e3)
            t_dec = None
            if ans["status"] == "found":
                self.fails = 0
                if ans["steps"]:
                    self.execute(ans)
                with st.lock:
                    st.arrived += 1
                return
            if ans["status"] in ("wait", "yield"):
                waits += 1
                if waits >= self.run_.max_waits or self.run_.stopping():
                    with st.lock:
                        st.gave_up += 1
                    return
                self.sleep_sim(self.run_.wait_s)
                continue
            # no_path, limit_reached, ...: another goal; a robot that finds none five times
            # in a row (standing where others leave it no way) backs off longer
            self.fails += 1
            self.sleep_sim(self.run_.wait_s * (10 if self.fails % 5 == 0 else 1))
            return

    def execute(self, ans: dict[str, Any]) -> None:
        st = self.run_.stats
        steps: list[dict[str, Any]] = ans["steps"]
        res = ans["reservation"]
        with st.lock:
            st.acked_grants.append(int(res["id"]))
        start = self.pose
        for k, step in enumerate(steps):
            self.sleep_sim(step_time(step))
            resp = self.call("progress", "POST", f"{self.base}/progress",
                             {"step": k, "status": "done"})
            if resp.status_code == 409 and self.committed(res, k, start.after(steps, k)):
                with st.lock:
                    st.resolved += 1
            elif resp.status_code != 200:
                self.error(f"progress {k}: {resp.status_code} {resp.text[:200]}")
                return
            with st.lock:
                st.acked_steps.append((int(res["id"]), k))
            self.pose = start.after(steps, k)

    def committed(self, res: dict[str, Any], k: int, pose: Pose) -> bool:
        """Whether step ``k`` (whose answer was lost with a killed server: the retry is a
        409) is in the state: the reservation's next step is past it, or (the last step) it
        is released with the robot standing at the step's end."""
        resp = self.call("state", "GET", f"/v1/rooms/{self.run_.room}")
        if resp.status_code != 200:
            return False
        state = resp.json()
        mine = [v for v in state["reservations"] if v["robot"] == self.rid]
        if mine:
            return mine[0]["id"] == res["id"] and mine[0]["steps"][0] == k + 1
        me = next(r for r in state["robots"] if r["id"] == self.rid)
        return same_pose(me, pose)


def same_pose(robot: dict[str, Any], pose: Pose) -> bool:
    return (robot["fixed"] == pose.fixed and list(robot["site"]) == list(pose.site)
            and bool(np.allclose(robot["q"], pose.q, atol=1e-9)))


# --- checkers (independent of db.world's grant code) ------------------------------------------


def double_grants(events: list[dict[str, Any]], room: str) -> tuple[int, int]:
    """(grants, double grants) of ``room`` in an event log: a grant (a ``reservation`` event
    with a ``plan``) is double when its boxes meet a box that another robot holds reserved
    at that moment of the replay."""
    held: dict[int, tuple[int, set[int]]] = {}
    grants = doubles = 0
    for ev in events:
        if ev["kind"] != "reservation" or ev["room"] != room:
            continue
        d = ev["data"]
        boxes = set(d.get("boxes") or ())
        if "plan" in d and d.get("state") == "active":
            grants += 1
            robot = int(d["robot"])
            if any(r != robot and boxes & b for r, b in held.values()):
                doubles += 1
        if d.get("state") == "released" or not boxes:
            held.pop(int(d["reservation"]), None)
        else:
            held[int(d["reservation"])] = (int(d["robot"]), boxes)
    return grants, doubles


def half_granted(world: Path) -> list[str]:
    """Reservations holding boxes whose plan is missing, another robot's, shorter than their
    steps, or not their robot's current plan (read with plain sqlite3)."""
    con = sqlite3.connect(f"file:{world}?mode=ro", uri=True)
    try:
        plans = {int(p): (int(r), len(json.loads(s)))
                 for p, r, s in con.execute("SELECT id, robot, steps FROM plans")}
        robots = {int(i): p for i, p in con.execute("SELECT id, plan FROM robots")}
        bad = []
        for rid, robot, plan, first, last, nxt, boxes, state in con.execute(
                "SELECT id, robot, plan, first_step, last_step, next_step, boxes, state FROM "
                "reservations WHERE state IN ('active', 'failed', 'stale')"):
            p = plans.get(int(plan))
            if p is None or p[0] != robot or not 0 <= first <= nxt <= last <= p[1] \
                    or robots.get(int(robot)) != plan or not json.loads(boxes):
                bad.append(f"reservation {rid} (robot {robot}, plan {plan}, steps {first}.."
                           f"{last}, next {nxt}, {state}): plan {p}, robot's plan "
                           f"{robots.get(int(robot))}")
        return bad
    finally:
        con.close()


def read_events(world: Path) -> list[dict[str, Any]]:
    con = sqlite3.connect(f"file:{world}?mode=ro", uri=True)
    try:
        return [{"seq": int(s), "room": room, "time": float(t), "kind": k, "robot": r,
                 "data": json.loads(d)} for s, room, t, k, r, d in con.execute(
                     "SELECT seq, room, time, kind, robot, data FROM events ORDER BY seq")]
    finally:
        con.close()


def lost_acks(events: list[dict[str, Any]], grants: list[int],
              steps: list[tuple[int, int]]) -> list[str]:
    """Acknowledged grants and step reports that the event log does not have."""
    granted = {int(e["data"]["reservation"]) for e in events
               if e["kind"] == "reservation" and "plan" in e["data"]}
    stepped = {(int(e["data"]["reservation"]), int(e["data"]["step"])) for e in events
               if e["kind"] == "reservation" and "step" in e["data"]
               and e["data"].get("state") in ("active", "released")}
    out = [f"grant of reservation {g}" for g in grants if g not in granted]
    out += [f"step {k} of reservation {g}" for g, k in steps if (g, k) not in stepped]
    return out


def percentiles(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs)
    return {"n": len(xs), "p50_ms": round(float(np.percentile(a, 50)), 2),
            "p99_ms": round(float(np.percentile(a, 99)), 2),
            "max_ms": round(float(a.max()), 2)}


def warm_up(server: Server, room_preset: str, start: tuple[str, list[int], list[float]],
            goal: list[int], log: Any, tries: int = 40, in_a_row: int = 6) -> dict[str, Any]:
    """Make every worker build the preset room's foothold graph (its first walk request in a
    room does: tens of seconds in the 32 x 32 x 16 room) before the clock starts: walks of
    one robot in a separate room ``warmup`` (same preset, so the same cached graph), each on a
    fresh connection (the kernel spreads them over the workers), until ``in_a_row`` answers
    in a row planned in under 2 s."""
    t0 = time.monotonic()
    hdr = {"Authorization": f"Bearer {ADMIN}"}
    httpx.put(f"{server.url}/v1/rooms/warmup", json={"preset": room_preset}, headers=hdr,
              timeout=600).raise_for_status()
    r = httpx.post(f"{server.url}/v1/rooms/warmup/robots", headers=hdr, timeout=600,
                   json={"name": "w", "fixed": start[0], "site": start[1], "q": start[2]})
    r.raise_for_status()
    rid, token = r.json()["id"], r.json()["token"]
    row, ms = 0, []
    for _ in range(tries):
        a = httpx.post(f"{server.url}/v1/rooms/warmup/robots/{rid}/walk", timeout=600,
                       headers={"Authorization": f"Bearer {token}"},
                       json={"goal": {"site": goal}})
        a.raise_for_status()
        ms.append(float(a.json().get("planning_ms") or 0.0))
        row = row + 1 if ms[-1] < 2000 else 0
        if row >= in_a_row:
            break
    out = {"s": round(time.monotonic() - t0, 2), "requests": len(ms),
           "planning_ms": [round(v) for v in ms]}
    print(f"  warm-up: {out}", file=log, flush=True)
    return out


def http_run(db: Path, room_preset: str, starts: list[tuple[str, list[int], list[float]]],
             goal_sites: np.ndarray, *, workers: int = 2, accel: float = 20.0,
             duration_s: float = 60.0, kills: int = 0, seed: int = 1, goal_dist: int = 4,
             walk_ms: float = 5000.0, lease_s: float = 600.0, wait_s: float = 2.0,
             max_waits: int = 20, tmp: Path | None = None, request_ms: float | None = None,
             log: Any = sys.stderr) -> dict[str, Any]:
    """One HTTP run (see the module docstring); ``kills`` SIGKILLs at random moments of the
    run's first ``duration_s`` (each followed by a restart)."""
    import tempfile

    base = Path(tmp) if tmp is not None else Path(tempfile.mkdtemp(prefix="fleet-http-"))
    world = base / "world.sqlite"
    server = Server(db, world, free_port(), workers, lease_s, walk_ms, request_ms)
    rng = random.Random(seed)
    out: dict[str, Any] = {"robots": len(starts), "workers": workers, "accel": accel,
                           "duration_s": duration_s, "kills": kills, "room": room_preset,
                           "lease_s": lease_s, "walk_budget_ms": walk_ms,
                           "load_before": [round(v, 2) for v in os.getloadavg()]}
    out["start_s"] = round(server.start(), 2)
    try:
        adm = httpx.Client(base_url=server.url, timeout=600.0,
                           headers={"Authorization": f"Bearer {ADMIN}"})
        g0 = [g for g in goal_sites.tolist() if 0 < abs(g[0] - starts[0][1][0])
              + abs(g[1] - starts[0][1][1]) <= 2] or goal_sites.tolist()[:1]
        out["warm_up"] = warm_up(server, room_preset, starts[0], g0[0], log)
        r = adm.put("/v1/rooms/bench", json={"preset": room_preset})
        r.raise_for_status()
        clients: list[Client] = []
        run = Run(server, "bench", accel, duration_s, goal_sites, goal_dist, seed, wait_s,
                  max_waits)
        for i, (fixed, site, q) in enumerate(starts):
            r = adm.post("/v1/rooms/bench/robots", json={"name": f"r{i}", "fixed": fixed,
                                                         "site": site, "q": q})
            if r.status_code != 200:
                raise RuntimeError(f"robot {i}: {r.status_code} {r.text}")
            clients.append(Client(run, r.json()["id"], r.json()["token"],
                                  Pose(fixed, list(site), list(q)), i))
        kill_at = sorted(rng.uniform(0.2, 0.8) * duration_s for _ in range(kills))
        run.t0 = time.monotonic()
        for c in clients:
            c.start()
        restarts: list[dict[str, Any]] = []
        for at in kill_at:
            time.sleep(max(0.0, at - (time.monotonic() - run.t0)))
            answered = sum(len(v) for v in run.stats.lat.values())
            run.windows.append((time.monotonic(), float("inf")))
            server.kill()
            t_kill = time.monotonic() - run.t0
            ev = read_events(world)
            rec: dict[str, Any] = {"at_s": round(t_kill, 2), "answered_before": answered,
                   "replay_violations": len(replay_events(ev)),
                   "half_granted": half_granted(world), "events": len(ev),
                   "load": [round(v, 2) for v in os.getloadavg()]}
            rec["restart_s"] = round(server.start(), 2)
            run.windows[-1] = (run.windows[-1][0], time.monotonic())
            print(f"  SIGKILL at {t_kill:.1f} s ({len(ev)} events, "
                  f"{rec['replay_violations']} violations, {len(rec['half_granted'])} "
                  f"half-granted); back after {rec['restart_s']} s", file=log, flush=True)
            restarts.append(rec)
        for c in clients:
            c.join()
        wall = time.monotonic() - run.t0
        st = run.stats
        final = adm.get("/v1/rooms/bench").json()
        adm.close()
        beliefs = {c.rid: c.pose for c in clients}
        misplaced = [f"robot {rb['id']} at {rb['fixed']} {rb['site']} (client: "
                     f"{beliefs[rb['id']]})" for rb in final["robots"]
                     if not same_pose(rb, beliefs[rb["id"]])]
    finally:
        server.stop()
    events = read_events(world)
    grants, doubles = double_grants(events, "bench")
    answered = sum(len(v) for v in st.lat.values())
    out.update({
        "wall_s": round(wall, 2), "requests": answered,
        "throughput_rps": round(answered / wall, 2) if wall > 0 else 0.0,
        "latency": {k: percentiles(v) for k, v in sorted(st.lat.items())},
        "server_planning": percentiles(st.planning_ms),
        "decide": percentiles(st.decide_ms),
        "http_status": dict(sorted(st.status.items())),
        "walk_status": dict(sorted(st.walk_status.items())),
        "arrived": st.arrived, "gave_up": st.gave_up,
        "waits": st.walk_status["wait"] + st.walk_status["yield"], "replans": st.replans,
        "acked_grants": len(st.acked_grants), "acked_steps": len(st.acked_steps),
        "attempts_without_server": st.attempts_failed, "requests_retried": st.retried,
        "resolved_after_kill": st.resolved,
        "events": len(events), "grants": grants, "double_grants": doubles,
        "replay_violations": replay_events(events)[:20],
        "lost_acknowledged": lost_acks(events, st.acked_grants, st.acked_steps)[:20],
        "misplaced": misplaced[:20], "final_reservations": len(final["reservations"]),
        "half_granted": half_granted(world)[:20], "errors": st.errors[:20],
        "n_errors": len(st.errors), "restarts": restarts,
        "load_after": [round(v, 2) for v in os.getloadavg()],
    })
    out["ok"] = bool(not out["replay_violations"] and not doubles
                     and not out["lost_acknowledged"] and not misplaced
                     and not out["half_granted"] and not st.errors
                     and not any(r["replay_violations"] or r["half_granted"]
                                 for r in restarts)
                     and not any(k.endswith(tuple(f" {c}" for c in range(500, 600)))
                                 for k in st.status))
    return out
