"""Every shell and Python example of the README and of docs/*.md is run here and does what its
text says.

Shell blocks (```bash) are read line by line (a trailing ``\\`` joins lines, ``# ...`` is the
text's comment). Each command is run for real:

- ``curl`` lines are sent to a live supervisor serving a real SRS database (the one the
  README's first command builds, for one connection type); ``localhost:8000`` is that server.
- ``roombots ...`` lines run the installed command in a subprocess. Three substitutions keep
  the run on this machine and fast, and nothing else is changed: the ports of ``serve`` and
  ``view`` come from ``ROOMBOTS_PORT``/``--port`` set to free ones, ``db/roombots.sqlite`` and
  ``FILE`` name files of the test, and ``build-db`` gets ``--limit 2`` (two source milestones per
  type) and an ``--out`` in the test's folder when the line has none.
- The set-up lines (``pip ...``) and the Docker lines cannot be run inside the suite (they are
  the suite, or need an engine this machine lacks): they are checked against ``.ci/run`` and the
  ``Dockerfile`` instead.
Python blocks (```python) are executed. A new example that none of these rules knows fails.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[1]
DOC_FILES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


@dataclass(frozen=True)
class Example:
    """One example: a shell command line (continuations joined) or a Python block."""

    file: str
    line: int
    kind: str  # "bash" | "python"
    text: str

    @property
    def id(self) -> str:
        return f"{self.file}:{self.line}"


def examples() -> list[Example]:
    out: list[Example] = []
    for path in DOC_FILES:
        text = path.read_text()
        for m in re.finditer(r"^```(bash|python)\n(.*?)^```", text, re.S | re.M):
            first = text[: m.start(2)].count("\n") + 1
            rel = str(path.relative_to(REPO))
            if m.group(1) == "python":
                out.append(Example(rel, first, "python", m.group(2)))
                continue
            pending, start = "", 0
            for k, raw in enumerate(m.group(2).splitlines()):
                if not pending:
                    start = first + k
                if raw.rstrip().endswith("\\"):
                    pending += raw.rstrip()[:-1] + " "
                    continue
                line = (pending + raw).strip()
                pending = ""
                if line and not line.startswith("#"):
                    out.append(Example(rel, start, "bash", line))
    return out


EXAMPLES = examples()


def words(line: str) -> list[str]:
    """The command's words, the text's trailing ``# comment`` dropped."""
    return shlex.split(line, comments=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_http(url: str, proc: subprocess.Popen[str] | None = None, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process exited ({proc.returncode}) before {url} answered:"
                                 f"\n{proc.stdout.read() if proc.stdout else ''}")
        try:
            if httpx.get(url, timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"{url} did not answer within {timeout} s")


def env_for(db: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROOMBOTS_")}
    env["PYTHONPATH"] = str(REPO)
    env["ROOMBOTS_DB"] = str(db)
    env.update(extra)
    return env


def roombots(args: list[str], env: dict[str, str], cwd: Path, timeout: float = 600
             ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cli", *args], env=env, cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def srs_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default database for one connection type: what the README's first command builds
    (every SRS milestone a source), so a path query answers as it would in production."""
    from tests.roombots.room.test_walk import full_srs_db

    return full_srs_db(tmp_path_factory)


@pytest.fixture(scope="module")
def supervisor(srs_db: Path) -> Iterator[str]:
    """``roombots serve --no-viewer`` on the SRS database, on a free port."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "serve", "--no-viewer", "--port", str(port)],
        env=env_for(srs_db), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_http(url + "/healthz", proc)
        yield url
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def first_program_of_the_docs() -> str:
    text = (REPO / "docs" / "instructions.md").read_text()
    m = re.search(r"^```text\n(.*?)^```", text, re.S | re.M)
    assert m, "docs/instructions.md has no program example"
    return m.group(1)


# --- the runners, one per kind of command ------------------------------------------------


def run_curl(argv: list[str], url: str) -> httpx.Response:
    method, headers, body, target = "GET", {}, None, None
    it = iter(argv[1:])
    for a in it:
        if a == "-s":
            continue
        if a == "-X":
            method = next(it)
        elif a == "-H":
            k, _, v = next(it).partition(":")
            headers[k.strip()] = v.strip()
        elif a == "-d":
            body = next(it)
            if method == "GET":
                method = "POST"
        elif a.startswith("-"):
            raise AssertionError(f"curl option {a} is not understood by this test")
        else:
            target = a
    assert target is not None and target.startswith("localhost:8000"), target
    full = url + target[len("localhost:8000"):]
    return httpx.request(method, full, headers=headers, content=body, timeout=60)


def check_curl(ex: Example, url: str) -> None:
    r = run_curl(words(ex.text), url)
    assert r.status_code == 200, f"{ex.id}: {r.status_code} {r.text}"
    body = r.json()
    if "/v1/path" in ex.text:
        # the text: a collision-free path of milestones around the posted obstacle
        assert body["status"] == "found", body
        req = json.loads(words(ex.text)[-1])
        blocked = {tuple(b) for b in req["occupancy"]["boxes"]}
        assert body["verified"] is True and body["steps"], body
        for step in body["steps"]:
            assert not blocked & {tuple(c) for c in step["cloud"]}, step
        # path[0] is the start as given, the last vector the goal up to whole turns
        # (each step adds its edge's wrapped increment; move units: S 3 per turn, M 4)
        turn = [3, 4, 3, 3, 4, 3]
        assert body["path"][0] == req["start"], body
        assert all((g - e) % t == 0 for g, e, t in zip(req["goal"], body["path"][-1], turn,
                                                       strict=True)), body
    elif "/v1/cloud" in ex.text:
        assert [0, 0, 0] in body["boxes"], body  # the root box is in every cloud
        assert len(body["boxes"]) > 4
    elif "/v1/info" in ex.text:
        assert "SRS" in json.dumps(body)


def check_serve(ex: Example, argv: list[str], db: Path, tmp_path: Path) -> None:
    api, viewer = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", *argv[1:]],
        env=env_for(db, ROOMBOTS_PORT=str(api), ROOMBOTS_VIEWER_PORT=str(viewer)),
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_http(f"http://127.0.0.1:{api}/healthz", proc)
        info = httpx.get(f"http://127.0.0.1:{api}/v1/info", timeout=30).json()
        assert "SRS" in json.dumps(info)
        if "--no-viewer" not in argv:  # "API on :8000 and viewer on :8080"
            wait_http(f"http://127.0.0.1:{viewer}/", proc)
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
    assert code == 0, f"{ex.id}: serve exited {code}"


def check_view(ex: Example, argv: list[str], supervisor: str, tmp_path: Path) -> None:
    port = free_port()
    args = [a.replace("http://127.0.0.1:8000", supervisor) for a in argv[1:]] + [
        "--port", str(port)]
    proc = subprocess.Popen([sys.executable, "-m", "cli", *args], env=env_for(tmp_path / "x"),
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        wait_http(f"http://127.0.0.1:{port}/", proc)
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
    assert code == 0, f"{ex.id}: view exited {code}"


def check_build_db(ex: Example, argv: list[str], tmp_path: Path) -> None:
    args = list(argv[1:])
    out = tmp_path / "built.sqlite"
    if "--out" in args:
        i = args.index("--out")
        out = tmp_path / args[i + 1]
        args[i + 1] = str(out)
    else:
        args += ["--out", str(out)]
    cluster = None
    if "--scheduler" in args:
        from dask.distributed import LocalCluster

        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        args[args.index("--scheduler") + 1] = cluster.scheduler_address
    try:
        r = roombots([*args, "--limit", "2", "--no-progress", "--json"],
                     env_for(tmp_path / "unused.sqlite"), tmp_path)
    finally:
        if cluster is not None:
            cluster.close()
    assert r.returncode == 0, f"{ex.id}: {r.stderr}"
    res = json.loads(r.stdout)
    assert out.exists()
    want = ([a for a in args[args.index("--connection") + 1:] if a.isupper()]
            if "--connection" in args else ["PAR", "SRZ", "PER", "SRS"])
    assert sorted(res["edges"]) == sorted(want), res["edges"]
    if "--direct-pairs" in args:
        info = roombots(["db-info", str(out)], env_for(out), tmp_path)
        assert info.returncode == 0, info.stderr
        direct = args[args.index("--direct-pairs") + 1:]
        counts = json.loads(info.stdout)["counts"]
        for conn in [a for a in direct if a.isupper()]:
            assert counts[conn]["direct_clouds"] > 0, counts


def check_roombots(ex: Example, argv: list[str], srs_db: Path, tmp_path: Path) -> None:
    args = [str(srs_db) if a == "db/roombots.sqlite" else a for a in argv[1:]]
    if "FILE" in args:
        prog = tmp_path / "walk.rb"
        prog.write_text(first_program_of_the_docs())
        args[args.index("FILE")] = str(prog)
    r = roombots(args, env_for(srs_db), tmp_path)
    assert r.returncode == 0, f"{ex.id}: exit {r.returncode}\n{r.stderr}"
    cmd = args[0]
    out = json.loads(r.stdout) if "--json" in args else None
    if cmd == "fk":  # "forward kinematics" of the U shape
        assert out is not None
        assert sorted(map(tuple, out["element_boxes"])) == [(0, 0, 0), (0, 0, 1), (1, 0, 0),
                                                             (1, 0, 1)]
    elif cmd == "ik":  # the U shape reaches the floor beside the root (conventions, example 2)
        assert out is not None and out["status"] == "reached", out
        assert [round(v) for v in out["q"]] == [0, 0, 1, 1, 0, 0], out
    elif cmd == "cloud":
        assert out is not None and [0, 0, 0] in out["boxes"]
    elif cmd == "shapes":
        assert out is not None and len(out["shapes"] if isinstance(out, dict) else out) == 1296
    elif cmd == "program":
        assert out is not None and out["ok"] is True, out.get("issues")
    elif cmd == "urdf":
        assert (tmp_path / "metamodule.urdf").read_text().startswith("<?xml")
        assert (tmp_path / "meshes").is_dir()
    elif cmd == "db-info":
        assert "SRS" in r.stdout
    elif cmd == "room":  # "a room file": it reads back as the preset
        from roombots.room.builders import preset

        out_file = tmp_path / args[args.index("--out") + 1]
        from roombots.room.room import Room

        room = Room.from_json(json.loads(out_file.read_text()))
        assert room.shape == preset(args[args.index("--preset") + 1]).shape
    elif cmd == "walk":  # "walk over the gap": found, verified, ends locked on the goal site
        assert out is not None and out["status"] == "found" and out["verified"], out
        assert out["steps"][-1]["kind"] == "lock", out["steps"][-1]
        goal = [int(a) for a in args[args.index("--goal-site") + 1:][:6]]
        assert out["steps"][-1]["site"][:6] == goal, out["steps"][-1]
    elif cmd == "relay":  # a relay planned offline: the chain, each leg from pick to put
        assert out is not None and out["status"] == "planned", out
        assert out["chain"] == list(range(1, 1 + args.count("--robot"))), out
        to = [float(a) for a in args[args.index("--to") + 1:][:3]]
        assert out["to"] == to and out["legs"][-1]["put"] == to, out
        assert out["start"] == out["legs"][0]["pick"], out
    else:
        raise AssertionError(f"{ex.id}: no check for `roombots {cmd}`: add one")


def check_setup(ex: Example) -> None:
    """The README's two set-up commands: the test command is the one `.ci/run` runs; the main
    command installs the package and starts `roombots serve` (run by the serve examples)."""
    ci = (REPO / ".ci" / "run").read_text()
    if ".[test]" in ex.text:
        assert ex.text in ci.splitlines(), f".ci/run does not run `{ex.text}`"
    else:
        assert ex.text == "pip install -e . && roombots serve", ex.text
        dockerfile = (REPO / "Dockerfile").read_text()
        assert "pip install -e ." in dockerfile


def check_docker(ex: Example) -> None:
    """No Docker engine here (README): the image's entry point is `roombots serve` with the
    ports the line publishes, and extra arguments (`--no-viewer`) are serve options."""
    dockerfile = (REPO / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["roombots", "serve"' in dockerfile
    for port in re.findall(r"-p (\d+):\1", ex.text):
        assert port in dockerfile
    if "--no-viewer" in ex.text:
        from cli import build_parser

        assert build_parser().parse_args(["serve", "--no-viewer"]).no_viewer


@pytest.mark.slow
@pytest.mark.parametrize("ex", EXAMPLES, ids=[e.id for e in EXAMPLES])
def test_example(ex: Example, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    if ex.kind == "python":
        exec(compile(ex.text, ex.id, "exec"), {"__name__": "__doc_example__"})
        return
    line = ex.text.rstrip("& ").strip()
    argv = words(line)
    if argv[0] == "pip":
        check_setup(ex)
    elif argv[0] == "docker":
        check_docker(ex)
    elif argv[0] == "curl":
        check_curl(ex, request.getfixturevalue("supervisor"))
    elif argv[0] == "roombots" and argv[1] == "serve":
        check_serve(ex, argv, request.getfixturevalue("srs_db"), tmp_path)
    elif argv[0] == "roombots" and argv[1] == "view":
        check_view(ex, argv, request.getfixturevalue("supervisor"), tmp_path)
    elif argv[0] == "roombots" and argv[1] == "build-db":
        check_build_db(ex, argv, tmp_path)
    elif argv[0] == "roombots":
        check_roombots(ex, argv, request.getfixturevalue("srs_db"), tmp_path)
    else:
        raise AssertionError(f"{ex.id}: `{argv[0]}` examples are not run by this test: add a rule")


def test_the_examples_are_found() -> None:
    ids = {e.file for e in EXAMPLES}
    assert {"README.md", "docs/api.md", "docs/database.md", "docs/clouds.md"} <= ids
    assert any("/v1/path" in e.text for e in EXAMPLES)
