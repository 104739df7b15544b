"""The fused obstacles prepared for the index in parts, kept between snapshots. Pure.

`PreparedParts.parts` turns the reports in force (in source order) and the other vehicles into
the `PreparedObstacles` parts that `ObstacleSet.merge` makes the snapshot's index of: the same
primitives, in the same order, as one build of all, at a fraction of its cost when little
changed. A large report (a cloud of PREPARED_ALONE_POINTS or more) is one part, prepared when it
arrives and kept while it is in force, so a small report elsewhere does not re-cluster it.
Consecutive small reports are prepared together as one part (a call per source would cost more
than the vectorised whole: a hundred small sources), again only when one of them changed.

Owns only that cache; knows nothing of policies, expiry or stamps (`fusion.core`). Pure; imports
geometry only: nothing of the codecs, the config or the links.
"""

from __future__ import annotations

from collections.abc import Sequence

from apf_companion.geometry import ObstacleSet, PreparedObstacles, Primitive

PREPARED_ALONE_POINTS = 512  # a report this large is indexed on its own and kept

# the primitives of each report of a part (compared by identity: a repeated report keeps its
# primitives), and the part prepared from them
_Part = tuple[tuple[tuple[Primitive, ...], ...], PreparedObstacles]


class PreparedParts:
    """The parts of the last `parts` call, by the first source of each, and the vehicles'."""

    def __init__(self, cell_size_m: float) -> None:
        self._cell_size_m = cell_size_m
        self._kept: dict[str, _Part] = {}
        self._vehicles: tuple[tuple[Primitive, ...], PreparedObstacles] | None = None

    def parts(
        self,
        reports: Sequence[tuple[str, tuple[Primitive, ...]]],
        vehicles: tuple[Primitive, ...],
    ) -> list[PreparedObstacles]:
        """Every report's primitives prepared, in the given order, then one part of the other
        vehicles' spheres (``vehicles``, compared by identity: the fusion keeps the same tuple
        while no vehicle moved)."""
        parts: list[PreparedObstacles] = []
        kept: dict[str, _Part] = {}
        run: list[tuple[str, tuple[Primitive, ...]]] = []

        def add(group: list[tuple[str, tuple[Primitive, ...]]]) -> None:
            name = group[0][0]
            held = tuple(primitives for _, primitives in group)
            cached = self._kept.get(name)
            if cached is None or cached[0] != held:
                primitives = [p for prims in held for p in prims]
                cached = (held, ObstacleSet.prepare(primitives, self._cell_size_m))
            kept[name] = cached
            parts.append(cached[1])

        for name, primitives in reports:
            if sum(p.points.shape[0] for p in primitives) >= PREPARED_ALONE_POINTS:
                if run:
                    add(run)
                    run = []
                add([(name, primitives)])
            else:
                run.append((name, primitives))
        if run:
            add(run)
        self._kept = kept
        if self._vehicles is None or self._vehicles[0] is not vehicles:
            self._vehicles = (vehicles, ObstacleSet.prepare(list(vehicles), self._cell_size_m))
        parts.append(self._vehicles[1])
        return parts
