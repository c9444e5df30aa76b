"""The layout of a compiled law's 1-d arrays (its constants C and its state S), declared once.

A law's arrays are named blocks laid end to end, most of them a pair (joint 1, then joint 2).
One `ArrayLayout` per array says which; from it come the integer offsets the compiled law
indexes with (module constants unpacked from `starts`, which numba folds in as literals), the
array a constructor builds (`pack`, which refuses a missing, unknown or mis-sized block), and
the named views the Python side reads (`view`). A law built on another one extends its layout
(`then`), so its blocks follow the other's wherever that one ends.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ArrayLayout:
    """Named blocks of a 1-d float array, in order, from offset `base`.

    Parameters
    ----------
    blocks:
        (name, width) per block, in array order; width 2 is a pair, one value per joint.
    base:
        where the first block starts: the size of the layout this one extends, 0 otherwise.
    """

    blocks: tuple[tuple[str, int], ...]
    base: int = 0

    def __post_init__(self) -> None:
        names = [n for n, _ in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"ArrayLayout: a block name repeats in {names}")
        if any(w < 1 for _, w in self.blocks):
            raise ValueError(f"ArrayLayout: every width must be >= 1, got {self.blocks}")

    @classmethod
    def of(cls, *blocks: str | tuple[str, int]) -> ArrayLayout:
        """A layout from block names (a pair each) or (name, width) tuples."""
        return cls(tuple((b, 2) if isinstance(b, str) else (b[0], int(b[1])) for b in blocks))

    def then(self, *blocks: str | tuple[str, int]) -> ArrayLayout:
        """The blocks a law built on this one appends: a layout starting where this one ends.
        Its names must not repeat this one's (a view by name would be ambiguous)."""
        more = ArrayLayout.of(*blocks)
        clash = {n for n, _ in more.blocks} & set(self.names)
        if clash:
            raise ValueError(f"ArrayLayout.then: {sorted(clash)} already named")
        return ArrayLayout(more.blocks, self.size)

    @property
    def names(self) -> tuple[str, ...]:
        """The block names, in order (this layout's own, not the one it extends)."""
        return tuple(n for n, _ in self.blocks)

    @property
    def starts(self) -> tuple[int, ...]:
        """Each block's offset in the whole array, in order: what a law module unpacks into the
        constants its compiled law indexes with."""
        out, k = [], self.base
        for _, w in self.blocks:
            out.append(k)
            k += w
        return tuple(out)

    @property
    def size(self) -> int:
        """The whole array's length up to this layout's end (the extended layout's included)."""
        return self.base + sum(w for _, w in self.blocks)

    def start(self, name: str) -> int:
        """The offset of block `name`."""
        return self.starts[self._index(name)]

    def view(self, a: FloatArray, name: str) -> FloatArray:
        """Block `name` of array `a` (a view: writing to it writes to `a`)."""
        i = self._index(name)
        k = self.starts[i]
        return a[k : k + self.blocks[i][1]]

    def pack(self, values: Mapping[str, Any], before: FloatArray | None = None) -> FloatArray:
        """The array with every block of this layout from `values` (by name), after `before`: the
        extended layout's array (None when this layout starts at 0). A block missing, unknown or
        of the wrong size is refused (ValueError)."""
        head = np.zeros(0) if before is None else np.asarray(before, dtype=float)
        if head.shape != (self.base,):
            raise ValueError(f"ArrayLayout.pack: expected {self.base} values before, got {head.shape}")
        missing = [n for n in self.names if n not in values]
        unknown = [n for n in values if n not in self.names]
        if missing or unknown:
            raise ValueError(f"ArrayLayout.pack: missing {missing}, unknown {unknown}")
        parts = [head]
        for n, w in self.blocks:
            v = np.ravel(np.asarray(values[n], dtype=float))
            if v.shape != (w,):
                raise ValueError(f"ArrayLayout.pack: block '{n}' takes {w} values, got {v.shape[0]}")
            parts.append(v)
        return np.concatenate(parts)

    def _index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no block '{name}' in {self.names}") from None
