"""The ranked buffers' vocabulary: a transition's tier, the constants they add to SB3's buffers and their checks, and
the two structures the ranking keeps (a k-th largest searched in a band, a growable index list)."""

from __future__ import annotations

import inspect
from enum import IntEnum
from typing import Any

import numpy as np


class Tier(IntEnum):
    """A stored transition's label: never sampled, in the uniform set, in the priority set, or no transition yet.

    The order matters: a reward's tier is the number of ranking thresholds strictly below it.
    """

    DROPPED = 0
    UNIFORM = 1
    PRIORITY = 2
    EMPTY = 3


#: The tiers as plain ints, which the code uses: NumPy compares an array with an IntEnum member ~5 us slower per call.
DROPPED, UNIFORM, PRIORITY, EMPTY = (int(tier) for tier in Tier)


#: The constants' allowed ranges: (low, high, low included, high included).
FRACTION_RANGES = {
    "priority_weight": (0, 1, True, True),
    "priority_fraction": (0, 1, True, False),
    "drop_fraction": (0, 1, True, False),
    "rerank_fraction": (0, 1, False, True),
}


# How the ranked buffers sample (buffers.py).
#: Below this share of the valid transitions the uniform set is sampled from its index list, not by rejection.
REJECTION_MIN_SHARE = 0.05
#: Rejection sampling draws this many times the candidates it needs (the set's expected hit rate is inside:
#: ``need / share``), plus a few (the second number), so that one round almost always suffices; then at most
#: ``REDRAW_ROUNDS`` rounds more.
OVERDRAW: dict[int, tuple[float, int]] = {Tier.PRIORITY: (1.1, 4), Tier.UNIFORM: (1.15, 8)}
REDRAW_ROUNDS = 3
#: The band kept around each threshold, in ranks: twice the ranks a threshold can move between two re-rankings,
#: plus this many.
BAND_SLACK = 16


def init_parameters(buffer_class: type) -> list[inspect.Parameter]:
    """The parameters of the ``__init__`` of every class ``buffer_class`` derives from, the class's own first: a
    subclass's ``__init__`` may pass its bases' keyword arguments on in ``**kwargs``."""
    own = [c for c in buffer_class.__mro__ if c is not object and "__init__" in vars(c)]
    return [p for c in own for p in inspect.signature(vars(c)["__init__"]).parameters.values()]


def own_constants(buffer_class: type) -> list[str]:
    """The constants a buffer class adds to SB3's buffers: the keyword arguments with a default (of any
    :func:`init_parameters`) that no SB3 class it derives from takes (``priority_weight``, ``alpha``,
    ``terminate_on_success``)."""
    sb3 = [c for c in buffer_class.__mro__ if c.__module__.startswith("stable_baselines3")]
    taken = {name for c in sb3 for name in inspect.signature(c).parameters}
    names = (p.name for p in init_parameters(buffer_class) if p.default is not p.empty and p.name not in taken)
    return list(dict.fromkeys(names))


def check_fractions(**values: Any) -> None:
    """Refuse, naming it, a constant that is not a real number in its range of :data:`FRACTION_RANGES`."""
    for name, value in values.items():
        low, high, low_in, high_in = FRACTION_RANGES[name]
        allowed = f"{'[' if low_in else '('}{low}, {high}{']' if high_in else ')'}"
        number = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
        if not number:
            raise TypeError(f"{name} must be a number in {allowed}, got {value!r} ({type(value).__name__})")
        if not ((low <= value if low_in else low < value) and (value <= high if high_in else value < high)):
            raise ValueError(f"{name} must be in {allowed}, got {value!r}")


class BandedSelect:
    """The k-th largest of an array, searched first in the band of values around the previous call's answer.

    Between two re-rankings at most ``rerank_fraction`` of the transitions changed, so the answer's rank moved by at
    most that much: partitioning the few values in the band is exact and touches fewer values than partitioning all
    of them (benchmarks/measure/buffer_throughput.py measures the whole sample, not this part alone).
    """

    def __init__(self) -> None:
        self.band: tuple[Any, Any] | None = None  # (low, high]: the values around the last answer

    def kth_largest(self, values: np.ndarray, k: int, margin: int) -> np.float32:
        n = values.size
        if self.band is not None:
            low, high = self.band
            above = int(np.count_nonzero(values > high))
            inside = values[(values > low) & (values <= high)]
            index = inside.size - (k - above)  # ascending position of the answer within the band
            if 0 <= index < inside.size:
                edges = [i for i in (index - margin, index + margin) if 0 <= i < inside.size]
                ordered = np.partition(inside, [index, *edges])
                self.band = (
                    ordered[index - margin] if index - margin >= 0 else low,
                    ordered[index + margin] if index + margin < inside.size else high,
                )
                return ordered[index]
        index = n - k
        kth = sorted({i for i in (index - margin, index, index + margin) if 0 <= i < n})
        ordered = np.partition(values, kth)
        low = ordered[index - margin] if index - margin >= 0 else -np.inf
        high = ordered[index + margin] if index + margin < n else np.inf
        self.band = (low, high)
        return ordered[index]


class IndexPool:
    """A growable list of flat indices (the priority set's members), read as one array view."""

    def __init__(self) -> None:
        self._array = np.zeros(0, dtype=np.intp)
        self.size = 0

    def reset(self, members: np.ndarray, room: int) -> None:
        """List ``members``, with room for ``room`` more before the array has to grow."""
        self._array = np.empty(len(members) + room, dtype=np.intp)
        self._array[: len(members)] = members
        self.size = len(members)

    def append(self, flat: np.ndarray | list[int]) -> None:
        end = self.size + len(flat)
        if end > len(self._array):
            grown = np.empty(max(end, 2 * len(self._array) + 16), dtype=np.intp)
            grown[: self.size] = self._array[: self.size]
            self._array = grown
        self._array[self.size : end] = flat
        self.size = end

    def view(self) -> np.ndarray:
        return self._array[: self.size]
