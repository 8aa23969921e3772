"""The rooms API builds a room's foothold graph once per process even when the first walk
requests come together (after a start or a restart under load each request built it itself:
minutes of planning for the first answers with 32 clients in the 32 x 32 x 16 room)."""

from __future__ import annotations

import threading

import pytest

from db.store import open_store
from roombots.room import builders, walk, walk_tables
from roombots.room.room import Room
from server.routes import rooms
from tests.roombots.room.test_walk import full_srs_db


def test_concurrent_first_walks_build_the_graph_once(
        tmp_path_factory: pytest.TempPathFactory) -> None:
    roadmap = open_store(full_srs_db(tmp_path_factory)).roadmap("SRS")
    base = builders.preset("furniture-8x8x4")
    room = Room(base.shape, base.solid, base.site_carrying, "prepare-once-test")
    walk.prepare_room(builders.preset("wall-5x5x4"), roadmap)  # the roadmap's tables first
    before = walk_tables._room_graph.cache_info()
    go = threading.Barrier(6)

    def first_walk() -> None:
        go.wait()
        rooms._prepare_once(room, roadmap)

    threads = [threading.Thread(target=first_walk) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = walk_tables._room_graph.cache_info()
    assert after.misses - before.misses == 1  # built once, not once per request
    assert (room, id(roadmap)) in rooms._prepared
    # and the graph is there: planning in the room finds it in the cache
    n = walk.prepare_room(room, roadmap)
    assert n > 0 and walk_tables._room_graph.cache_info().misses == after.misses
