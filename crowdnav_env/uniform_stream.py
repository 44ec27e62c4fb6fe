"""The doubles that a Generator's ``random()`` calls return, drawn ahead in blocks.

``rng.random(shape)`` fills its array with one double after another from the bit generator
(``next_double``), so k doubles come out the same whether drawn by one call of ``rng.random(k)``,
by k calls of ``rng.random()`` or by calls of ``rng.random((m, 3))`` for any split of k into 3 m
(the 32-bit buffer that some ``integers`` calls leave in the bit generator is not touched).
A :class:`UniformStream` draws blocks ahead, hands its reader the doubles in order, and on
:meth:`close` puts the Generator where the doubles the reader took would leave it, so the
Generator's state afterwards is exactly that of the one-call-per-use code it replaces.
"""

from __future__ import annotations

import numpy as np

__all__ = ["UniformStream"]

#: bit generators whose ``advance(delta)`` moves the state by delta 64-bit outputs, one per double
_ADVANCEABLE = (np.random.PCG64, np.random.PCG64DXSM)
_REDRAW_CHUNK = 1 << 20  # doubles re-drawn per call when rewinding a bit generator without advance


class UniformStream:
    """The uniform doubles in [0, 1) of ``rng``'s ``random()``, drawn ahead.

    :meth:`window` shows the next doubles without taking them, :meth:`take` takes them; call
    :meth:`close` when done (also after an error): ``rng`` is then exactly as if every double taken
    had been drawn by ``rng.random`` and nothing else. Until then ``rng`` must not be used.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._bit_generator = rng.bit_generator
        self._start_state = self._bit_generator.state  # to rewind to
        self._buffer = np.empty(0)  # doubles [self._base, self._base + len) of the stream
        self._base = 0
        self.taken = 0  # doubles taken so far: the stream index of the next one
        self._closed = False

    @property
    def drawn(self) -> int:
        """Doubles drawn from ``rng`` so far (taken or ahead)."""
        return self._base + self._buffer.shape[0]

    def window(self, count: int, ahead: int = 0) -> np.ndarray:
        """Every double drawn and not yet taken, at least ``count`` of them (a read-only view, from
        the next one on; nothing is taken). When fewer are drawn, the buffer is filled up to
        ``max(count, ahead)``."""
        start = self.taken - self._base
        if start + count > self._buffer.shape[0]:
            self._extend(max(count, ahead))
            start = 0
        view = self._buffer[start:]
        view.flags.writeable = False
        return view

    def take(self, count: int) -> None:
        """Take the next ``count`` doubles, which :meth:`window` has shown."""
        if not 0 <= count <= self.drawn - self.taken:
            raise ValueError(f"can take 0 to {self.drawn - self.taken} doubles (the ones drawn), got {count}")
        self.taken += count

    def _extend(self, count: int) -> None:
        """Keep the doubles not yet taken and draw more, so that ``count`` follow the next one."""
        if self._closed:
            raise RuntimeError("the stream is closed: its Generator has been rewound")
        keep = self._buffer[self.taken - self._base:]
        fresh = self._rng.random(count - keep.shape[0])
        self._base = self.taken
        self._buffer = np.concatenate([keep, fresh]) if keep.shape[0] else fresh

    def close(self) -> None:
        """Put ``rng`` where the doubles taken leave it (idempotent)."""
        if self._closed:
            return
        self._closed = True
        surplus = self.drawn - self.taken
        if surplus == 0:
            return
        bit_generator = self._bit_generator
        if isinstance(bit_generator, _ADVANCEABLE):
            bit_generator.advance(-surplus)
            state = self._start_state
            if state["has_uint32"]:  # advance clears the buffered 32-bit half-output; random() never used it
                now = bit_generator.state
                now["has_uint32"], now["uinteger"] = state["has_uint32"], state["uinteger"]
                bit_generator.state = now
            return
        bit_generator.state = self._start_state  # no advance: draw the taken doubles again from the start
        left = self.taken
        while left > 0:
            step = min(left, _REDRAW_CHUNK)
            self._rng.random(step)
            left -= step
