"""Which starts of a member its lanes run, and what the ended ones left (host side).

A member's solve is a sequence of starts numbered 0 to ``last_start``: its given start, then
one per restart seed (:func:`jaxavoid.solver.starts.restart`). The first start that ends
without failing, or the last start, gives the result. A lane pool may run later starts of a
member beside its current one (*speculation*, :mod:`jaxavoid.batch.lanes`): the starts are then
cut into *ranges*, each run by one lane from its first start up to its last (the start before
the next range's first), and a lane is done when its start number passes its last.
:class:`StartRanges` keeps, per member, the first start of every running range and what every
ended range left, and merges them in order into the result of a single solve: the state of the
start that ended it, with the iterations of the failed starts before it added.
"""

from __future__ import annotations

import itertools
from typing import Any, NamedTuple


class Ended(NamedTuple):
    """What an ended range left.

    Attributes:
      end: number of the start after the range's last start that ran.
      iterations: steps the range took.
      state: the host state of a start that ended the solve; None where every start of the
        range failed (the lane passed its last start).
    """

    end: int
    iterations: int
    state: Any


class StartRanges:
    """The ranges of starts of ``members`` members, each solved over starts 0 to
    ``last_start``."""

    def __init__(self, members: int, last_start: int):
        self.last_start = last_start
        self.running: list[set[int]] = [set() for _ in range(members)]
        self.ended: list[dict[int, Ended]] = [{} for _ in range(members)]

    def begin(self, member: int, first: int) -> None:
        """A lane starts running ``member`` from start number ``first``."""
        self.running[member].add(first)

    def end(self, member: int, first: int, start: int, iterations: int, start_iteration: int,
            last: int, state: Any) -> None:
        """The lane of the range from ``first`` is done at start number ``start`` after
        ``iterations`` steps (``start_iteration`` of them before ``start`` began); it had
        ``last`` as its last start, and ``state`` is its host state (needed only where
        ``start <= last``: that start ended the solve)."""
        self.running[member].discard(first)
        if start > last:
            self.ended[member][first] = Ended(start, start_iteration, None)
        else:
            self.ended[member][first] = Ended(start + 1, iterations, state)

    def drop(self, member: int, first: int) -> None:
        """The lane of the range from ``first`` stops; the range before takes its starts."""
        self.running[member].discard(first)

    def forget(self, member: int) -> None:
        """The member is resolved: its ranges are let go."""
        self.running[member].clear()
        self.ended[member].clear()

    def result(self, member: int) -> tuple[int, Any] | None:
        """``(iterations, state)`` of the member's solve once the ranges from start 0 reach a
        start that ended it, else None."""
        first, total = 0, 0
        ended = self.ended[member]
        while first in ended:
            range_ = ended[first]
            total += range_.iterations
            if range_.state is not None:
                return total, range_.state
            first = range_.end
        return None

    def firsts(self, member: int) -> list[int]:
        """First starts of the member's ranges, running or ended, in order."""
        return sorted(itertools.chain(self.running[member], self.ended[member]))

    def last_of(self, member: int, first: int) -> int:
        """Last start of the range from ``first``: the one before the next range's first."""
        later = [b for b in self.firsts(member) if b > first]
        return min(later) - 1 if later else self.last_start

    def splittable(self, member: int) -> int | None:
        """First start of the member's last range where it is running (a lane may take its
        later starts), else None."""
        firsts = self.firsts(member)
        return firsts[-1] if firsts and firsts[-1] in self.running[member] else None

    def droppable(self, member: int, first: int) -> bool:
        """Whether the running range from ``first`` may stop: a running range before it
        would take its starts (never the member's first running range)."""
        before = [b for b in self.firsts(member) if b < first]
        return bool(before) and before[-1] in self.running[member]

    def ended_iterations(self, member: int) -> int:
        """Steps of the member's ended ranges."""
        return sum(r.iterations for r in self.ended[member].values())
