-- The world database of the supervisor (issue 15): rooms, robots, plates, plans,
-- reservations, waits and an append-only event log. SQLite in WAL mode, its own writable
-- file (the cloud database stays read-only). Box sets are JSON lists of flat room keys
-- (k * ny + j) * nx + i; joint vectors are JSON lists in move units; sites JSON lists of 7.
-- Every exclusive decision is taken inside one BEGIN IMMEDIATE transaction (db/world.py).

CREATE TABLE IF NOT EXISTS world_meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);

CREATE TABLE IF NOT EXISTS rooms (
    name     TEXT PRIMARY KEY,
    room     TEXT NOT NULL,            -- the room JSON (roombots.room format, bits)
    version  INTEGER NOT NULL,         -- 1, 2, ... each PUT
    updated  REAL NOT NULL
);

CREATE TABLE IF NOT EXISTS robots (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    room        TEXT NOT NULL REFERENCES rooms(name),
    name        TEXT NOT NULL,
    connection  TEXT NOT NULL,
    fixed       TEXT NOT NULL,         -- C0X | C3X
    site        TEXT NOT NULL,         -- [i, j, k, sx, sy, sz, r]
    q           TEXT NOT NULL,         -- [6] move units
    boxes       TEXT NOT NULL,         -- its current boxes (flat keys)
    state       TEXT NOT NULL,         -- idle | moving | waiting | failed | stale
    token_sha   TEXT NOT NULL,         -- sha256 of its bearer token
    plan        INTEGER,               -- its current plan, if any
    created     REAL NOT NULL,
    UNIQUE (room, name)
);

CREATE TABLE IF NOT EXISTS plates (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    room     TEXT NOT NULL REFERENCES rooms(name),
    name     TEXT NOT NULL,
    boxes    TEXT NOT NULL,            -- the boxes it lies in (flat keys); [] while carried
    state    TEXT NOT NULL,            -- lying | carried | delivered
    carrier  INTEGER,                  -- the robot carrying it
    UNIQUE (room, name)
);

CREATE TABLE IF NOT EXISTS plans (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    room     TEXT NOT NULL,
    robot    INTEGER NOT NULL REFERENCES robots(id),
    goal     TEXT NOT NULL,            -- the goal as posted (JSON)
    steps    TEXT NOT NULL,            -- the walk steps (JSON, walk_view steps + boxes + after)
    created  REAL NOT NULL
);

CREATE TABLE IF NOT EXISTS reservations (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    room        TEXT NOT NULL,
    robot       INTEGER NOT NULL REFERENCES robots(id),
    plan        INTEGER NOT NULL REFERENCES plans(id),
    first_step  INTEGER NOT NULL,      -- plan steps first_step .. last_step - 1
    last_step   INTEGER NOT NULL,
    next_step   INTEGER NOT NULL,      -- the next step to be reported done
    boxes       TEXT NOT NULL,         -- what it holds now (flat keys)
    state       TEXT NOT NULL,         -- active | failed | stale | released
    expires_at  REAL NOT NULL,
    created     REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS reservations_room ON reservations (room, state);

CREATE TABLE IF NOT EXISTS waits (
    robot        INTEGER PRIMARY KEY REFERENCES robots(id),
    room         TEXT NOT NULL,
    waiting_for  TEXT NOT NULL,        -- [robot ids]
    since        REAL NOT NULL
);

CREATE TABLE IF NOT EXISTS events (
    seq    INTEGER PRIMARY KEY AUTOINCREMENT,
    room   TEXT NOT NULL,
    time   REAL NOT NULL,
    kind   TEXT NOT NULL,
    robot  INTEGER,
    data   TEXT NOT NULL               -- JSON
);
CREATE INDEX IF NOT EXISTS events_room ON events (room, seq);

-- The plate relay (roombots/room/relay.py, db/relay.py): where a plate lies (its pose, as
-- {at: [x, y, z], roll}) and the relay tasks (their legs and the plan of each granted leg).
CREATE TABLE IF NOT EXISTS plate_poses (
    plate  INTEGER PRIMARY KEY REFERENCES plates(id),
    pose   TEXT NOT NULL
);

CREATE TABLE IF NOT EXISTS relay_tasks (
    id       INTEGER PRIMARY KEY AUTOINCREMENT,
    room     TEXT NOT NULL,
    plate    INTEGER NOT NULL REFERENCES plates(id),
    target   TEXT NOT NULL,            -- {at: [x, y, z]}
    legs     TEXT NOT NULL,            -- [{robot, pick, put, steps}]
    plans    TEXT NOT NULL,            -- [plan id | null] per leg
    leg      INTEGER NOT NULL,         -- the leg in progress (or next to grant)
    state    TEXT NOT NULL,            -- running | done
    created  REAL NOT NULL
);
