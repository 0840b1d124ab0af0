"""Undo/redo over a sequence of immutable scenes (or any values).

Scenes never change, so a history is just a list of them and a cursor: an edit
pushes the new scene (dropping any redo branch), undo/redo move the cursor.
"""

from __future__ import annotations

from typing import Generic, TypeVar

__all__ = ["History"]

T = TypeVar("T")


class History(Generic[T]):
    """Linear undo/redo history.

    Args:
        initial: the first state.
        limit: keep at most this many undo steps (oldest dropped); None keeps all.

    Example::

        h = History(scene)
        h.push(h.current.add_pin(a, b))
        h.undo()            # -> scene without the pin
        h.redo()            # -> scene with it again
    """

    def __init__(self, initial: T, limit: int | None = None):
        if limit is not None and (not isinstance(limit, int) or limit < 0):
            raise ValueError(f"limit must be a non-negative integer or None, got {limit!r}")
        self._states: list[T] = [initial]
        self._pos = 0
        self.limit = limit

    @property
    def current(self) -> T:
        """The state the cursor is on."""
        return self._states[self._pos]

    @property
    def can_undo(self) -> bool:
        return self._pos > 0

    @property
    def can_redo(self) -> bool:
        return self._pos < len(self._states) - 1

    def push(self, state: T) -> T:
        """Make ``state`` current; the redo branch is discarded. Returns ``state``."""
        del self._states[self._pos + 1 :]
        self._states.append(state)
        if self.limit is not None and len(self._states) > self.limit + 1:
            del self._states[: len(self._states) - self.limit - 1]
        self._pos = len(self._states) - 1
        return state

    def undo(self) -> T:
        """Step back and return the new current state. Raises IndexError if nothing to undo."""
        if not self.can_undo:
            raise IndexError("nothing to undo")
        self._pos -= 1
        return self.current

    def redo(self) -> T:
        """Step forward and return the new current state. Raises IndexError if nothing to redo."""
        if not self.can_redo:
            raise IndexError("nothing to redo")
        self._pos += 1
        return self.current

    def __len__(self) -> int:
        """Number of states held (undo steps + 1 + redo steps)."""
        return len(self._states)

    @property
    def position(self) -> int:
        """Index of the current state among the held ones."""
        return self._pos
