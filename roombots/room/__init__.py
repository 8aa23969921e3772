"""Room-scale code: rooms, sites, footholds, locomotion, reservations, cooperative lifts.
May import every other package of :mod:`roombots`."""
