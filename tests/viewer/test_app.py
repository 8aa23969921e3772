"""The viewer against a real supervisor over HTTP (no browser): what it draws is what the
API says; failures are shown."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from roombots import model
from tests.viewer.conftest import RunningSupervisor, free_port, wait_for
from viewer.app import ViewerHandle
from viewer.client import SupervisorClient, SupervisorError


def test_client_reports_an_unreachable_supervisor() -> None:
    client = SupervisorClient(f"http://127.0.0.1:{free_port()}", timeout_s=2.0)
    with pytest.raises(SupervisorError, match="cannot reach the supervisor"):
        client.info()
    with pytest.raises(ValueError, match="server_url"):
        SupervisorClient("localhost:8000")


def test_client_reports_the_servers_detail(supervisor: RunningSupervisor) -> None:
    client = SupervisorClient(supervisor.url)
    with pytest.raises(SupervisorError, match=r"POST /v1/path -> 422") as err:
        client.path(supervisor.connection, supervisor.start, supervisor.goal, [[99, 0, 0]])
    assert err.value.status_code == 422


def test_the_viewer_draws_what_the_supervisor_says(
    viewer: ViewerHandle, supervisor: RunningSupervisor
) -> None:
    app = viewer.app
    scene = app.scene
    assert scene is not None
    assert viewer.url.startswith("http://127.0.0.1:")
    # Floor preset: the grid's row k = -1, drawn as one batched mesh.
    grid = app.state.grid
    assert grid is not None
    assert len(app.obstacles) == grid.shape[0] * grid.shape[1]
    assert set(app.obstacles[:, 2].tolist()) == {-1}
    # Start and goal metamodules at the chosen joints.
    np.testing.assert_allclose(scene.robots[0].q, model.rad_from_move(supervisor.start))
    np.testing.assert_allclose(scene.robots[1].q, model.rad_from_move(supervisor.goal))

    # Find path: the scene receives the path's steps and their clouds.
    app._run(app.find_path)
    reply = app.state.last_path
    assert reply is not None and reply.status == "found", app.state.last_error
    assert len(scene.step_clouds) == len(reply.steps) >= 1
    for drawn, step in zip(scene.step_clouds, reply.steps, strict=True):
        assert {tuple(b) for b in drawn.tolist()} == {tuple(b) for b in step.cloud.tolist()}
    assert "found" in app.result_md.content and "edges checked" in app.result_md.content
    wait_for(lambda: not app.player.playing, timeout=60.0)
    # At the end the metamodule stands at the goal (joints equal modulo 2π).
    d = model.wrap_angle(scene.robots[0].q - model.rad_from_move(supervisor.goal))
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    assert scene.visible_steps() == list(range(len(reply.steps)))

    # The cloud of start -> goal equals the API's, box for box (or its error is shown).
    app._run(app.show_cloud)
    r = httpx.get(f"{supervisor.url}/v1/cloud", params={
        "connection": supervisor.connection, "units": "move",
        "from": ",".join(map(str, supervisor.start)), "to": ",".join(map(str, supervisor.goal)),
    })
    if r.status_code == 200:
        api = {tuple(b) for b in r.json()["boxes"]}
        assert {tuple(b) for b in scene.cloud_boxes.tolist()} == api
        h = viewer.server.scene.get_handle_by_name("/cloud")
        assert h is not None
        drawn = np.rint(np.asarray(h.batched_positions) / model.BOX).astype(np.int64)
        assert {tuple(b) for b in drawn.tolist()} == api
        hit = {tuple(b) for b in app.obstacles.tolist()} & api
        assert int(scene.cloud_colliding.sum()) == len(hit)
    else:
        assert app.state.last_error is not None and str(r.status_code) in app.state.last_error


def test_errors_are_shown_in_the_gui(viewer: ViewerHandle) -> None:
    app = viewer.app
    app.program_txt.value = "jump 1 2 3\n"
    app._run(app.run_program)
    assert app.state.last_error is not None
    assert "/v1/programs" in app.state.last_error
    assert app.state.last_error in app.result_md.content


def test_clicks_add_and_remove_boxes(viewer: ViewerHandle) -> None:
    app = viewer.app
    n = len(app.obstacles)
    grid = app.state.grid
    assert grid is not None
    i = grid.hi[0]  # the last column of the grid, where nothing stands on the floor
    down = ([i * model.BOX, 0.0, 1.0], [0.0, 0.0, -1.0])
    placed = app.click_box(*down, remove=False)
    assert placed == (i, 0, 0)
    assert len(app.obstacles) == n + 1
    assert app.click_box(*down, remove=True) == (i, 0, 0)
    assert len(app.obstacles) == n
    app.set_obstacles(np.zeros((0, 3), dtype=np.int64))
    assert len(app.obstacles) == 0
    with pytest.raises(ValueError, match="inside the grid"):
        app.set_obstacles([[99, 0, 0]])


def _sub_centres_root(app) -> np.ndarray:  # type: ignore[no-untyped-def]
    rb = app.scene.robots[0]
    return rb.sub_centres_root @ rb.root2world.T + rb.root_position


def test_program_with_a_root_swap_is_drawn_continuously(viewer: ViewerHandle) -> None:
    app = viewer.app
    app.set_shape("start", [0, 0, 0, 0, 0, 0])
    app.program_txt.value = ("move 0 0 1 1 0 0\nlock 1 C3X\nunlock 0 C0X\n"
                             "movebw 0 0 0 0 0 0\n")
    app._run(app.run_program)
    reply = app.state.last_program
    assert reply is not None, app.state.last_error
    app.player.pause()
    tl = app.player.timeline
    assert tl is not None and tl.label == "program" and tl.n_steps == 2
    assert tl.step_backward is not None and tl.step_backward.tolist() == [False, True]
    # The clouds drawn are the moves' clouds, in world boxes through each move's root frame.
    for drawn, move in zip(app.scene.step_clouds, reply.moves, strict=True):
        t = np.asarray(move["root2world"])
        expected = {tuple(np.rint((t[:3, :3] @ (np.asarray(b) * model.BOX) + t[:3, 3])
                                  / model.BOX).astype(int).tolist()) for b in move["cloud"]}
        assert {tuple(b) for b in drawn.tolist()} == expected
    # Just before and just after the root swap the metamodule is in the same place.
    swap = float(tl.step_starts[1])
    app.player.seek(swap - 1e-6)
    before = _sub_centres_root(app)
    assert not app.scene.robots[0].backward
    app.player.seek(swap + 1e-6)
    after = _sub_centres_root(app)
    assert app.scene.robots[0].backward
    np.testing.assert_allclose(after, before, atol=1e-3)
    # At the end: the last sample of the trajectory.
    app.player.seek(tl.duration)
    np.testing.assert_allclose(app.scene.robots[0].q, reply.q[-1])


def test_plate_program_carries_the_plate(viewer: ViewerHandle) -> None:
    from roombots.programs.plates import held_plate_pose

    app = viewer.app
    app.set_shape("start", [0, 0, 0, 0, 0, 0])
    app.set_obstacles(np.zeros((0, 3), dtype=np.int64))
    app.program_txt.value = "plate 1 0 0\nmove 0 0 1 1 0 0\ngrab\nmove 0 0 0 0 0 0\n"
    app._run(app.run_program)
    reply = app.state.last_program
    assert reply is not None, app.state.last_error
    grabs = [e for e in reply.plate_events if e["action"] == "grab"]
    if not grabs:
        pytest.skip(f"the supervisor's program did not grab the plate: {reply.issues}")
    app.player.pause()
    tl = app.player.timeline
    assert tl is not None
    app.player.seek(0.0)
    plate = app.scene.plates["0"]
    np.testing.assert_allclose(plate.plate2world, reply.plate_events[0]["plate2world"])
    assert plate.carrier is None
    app.player.seek(tl.duration)
    assert plate.carrier == (0, grabs[0]["connector"])
    expected = held_plate_pose(reply.q[-1], app.connection_dd.value, grabs[0]["connector"])
    np.testing.assert_allclose(plate.plate2world, expected, atol=1e-6)


def test_plate_demo_runs_and_shows_the_plate(
    viewer: ViewerHandle, monkeypatch: pytest.MonkeyPatch
) -> None:
    import viewer.app as viewer_app

    # The hand-over's IK search takes a minute; the demo's plumbing is what is tested here.
    b_root2world = np.eye(4)
    b_root2world[:3, 3] = [0.0, -0.22, 0.0]
    monkeypatch.setattr(viewer_app, "plate_demo", lambda: viewer_app.PlateDemo(
        viewer_app.PLATE_DEMO, b_root2world, None, "a test"))
    app = viewer.app
    app._run(app.plate_demo)
    reply = app.state.last_program
    assert reply is not None, app.state.last_error
    assert app.program_txt.value.startswith("#")
    assert "**Program:**" in app.result_md.content
    app.player.pause()
    app.player.seek(0.0)
    assert app.scene is not None and "0" in app.scene.plates
    assert "Plate demo: a test" in app.result_md.content
    # Metamodule B stands in the I shape at its root frame.
    assert len(app.scene.robots) == 3
    np.testing.assert_allclose(app.scene.robots[2].root_position, [0.0, -0.22, 0.0])
