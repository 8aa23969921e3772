-- Roombots cloud database, schema version 1 (format: docs/database.md).
-- Written by db/build.py into <out>.partial, checked, then renamed over <out>.

-- Build parameters and results, one JSON value per key (see docs/database.md, "meta").
CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL          -- JSON
) WITHOUT ROWID;

-- The valid shape positions of each connection type (id = row of the shape table).
CREATE TABLE IF NOT EXISTS milestones (
    connection TEXT    NOT NULL,  -- PAR | SRZ | PER | SRS
    id         INTEGER NOT NULL,  -- 0..1295, row of roombots.shapes.shape_table
    q0 REAL NOT NULL, q1 REAL NOT NULL, q2 REAL NOT NULL,   -- joint vector (rad)
    q3 REAL NOT NULL, q4 REAL NOT NULL, q5 REAL NOT NULL,
    u0 INTEGER NOT NULL, u1 INTEGER NOT NULL, u2 INTEGER NOT NULL,  -- the same in move units
    u3 INTEGER NOT NULL, u4 INTEGER NOT NULL, u5 INTEGER NOT NULL,
    element_boxes TEXT NOT NULL,  -- JSON [[i,j,k] x 4], elements in chain order
    end_x REAL NOT NULL, end_y REAL NOT NULL, end_z REAL NOT NULL,  -- end connector (m)
    name TEXT NOT NULL,           -- e.g. "U (0,0,0) (0,0,1) (1,0,1) (1,0,0)"
    kind TEXT NOT NULL,           -- I | L | S | 3dS | U
    PRIMARY KEY (connection, id)
) WITHOUT ROWID;

-- Directed neighbour moves src -> dst (the wrapped joint difference); self-colliding
-- moves are not stored (meta "counts" says how many were dropped).
CREATE TABLE IF NOT EXISTS edges (
    connection TEXT    NOT NULL,
    src        INTEGER NOT NULL,  -- milestone id
    dst        INTEGER NOT NULL,  -- milestone id
    cloud      BLOB    NOT NULL,  -- bitset over the grid: n_words uint64, little-endian
    cloud_size INTEGER NOT NULL,  -- number of boxes
    duration   REAL    NOT NULL,  -- s, under the motion law
    eetl       REAL    NOT NULL,  -- end-effector trajectory length (m)
    PRIMARY KEY (connection, src, dst)
) WITHOUT ROWID;

-- Optional (--direct-pairs): the direct move between every ordered pair of shape
-- positions with joint 5 at 0 (ignoring the last servo), to the absolute target.
CREATE TABLE IF NOT EXISTS direct_clouds (
    connection TEXT    NOT NULL,
    src        INTEGER NOT NULL,  -- milestone id (u5 = 0)
    dst        INTEGER NOT NULL,  -- milestone id (u5 = 0)
    cloud      BLOB    NOT NULL,  -- as in edges
    cloud_size INTEGER NOT NULL,
    duration   REAL    NOT NULL,
    self_collision TEXT,          -- NULL, or JSON {"submodules": [a, b], "time_s": t}
    PRIMARY KEY (connection, src, dst)
) WITHOUT ROWID;

-- Optional (build-db --resolution fine): the fine level, table fine_clouds, created by
-- db/build.py (FINE_TABLE) only in such a build, so that this schema and the default
-- database stay as they were; format in docs/database.md, "The fine level".
