"""Room-scale code: rooms, sites, footholds, locomotion, reservations, cooperative lifts.
May import every other package of :mod:`roombots`.

- :mod:`roombots.room.room`: the :class:`~roombots.room.room.Room` value (solid and
  site-carrying boxes, sites, box lists and bitsets, the JSON format, size limits);
- :mod:`roombots.room.builders`: floor, walls, table, step, gap, and the benchmark presets;
- :mod:`roombots.room.placement`: the 24 cube rotations and box-to-box placements;
- :mod:`roombots.room.footholds`: site frames, footholds, ``root2world`` (C0X held), the C3X
  held poses, and ``cloud2world`` / ``cloud_q`` (which stored clouds serve a foothold);
- :mod:`roombots.room.occupancy`: the room as the occupancy bitset of a foothold's cloud frame.

See docs/room.md.
"""
