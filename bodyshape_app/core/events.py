"""Change signals without Qt: connect, disconnect, emit, block.

A small cousin of napari's ``EventedModel`` events: an object that changes
(the :class:`~bodyshape_app.app.state.AppState`) owns an :class:`Events`
container with one :class:`Signal` per field; a widget connects to the
fields it shows when it is made and disconnects when it closes.  A widget
that writes a value back to the object can block that field's signal for
the write (:meth:`Signal.blocked`), so it does not hear its own change and
loop.
"""

from __future__ import annotations

from contextlib import ExitStack, contextmanager
from typing import Any, Callable, Iterator

Callback = Callable[[Any], None]


class Signal:
    """One field's change signal.

    Callbacks are called in the order they were connected, with the field's
    new value, on the thread that emits (the GUI thread, in the app).

    Parameters
    ----------
    name : str
        The field's name, for messages and ``repr``.
    """

    def __init__(self, name: str = ""):
        self.name = name
        self._callbacks: list[Callback] = []
        self._blocked = 0
        self._muted: dict[Callback, int] = {}  # callback -> nesting of blocked(callback)

    def __repr__(self) -> str:
        return f"<Signal {self.name!r}: {len(self._callbacks)} connected>"

    def __len__(self) -> int:
        return len(self._callbacks)

    def connect(self, callback: Callback) -> Callback:
        """Call ``callback(value)`` on each emit; connecting twice is once.

        Returns ``callback``, so this works as a decorator.
        """
        if callback not in self._callbacks:
            self._callbacks.append(callback)
        return callback

    def disconnect(self, callback: Callback | None = None) -> None:
        """Stop calling ``callback`` (every callback when None).

        Disconnecting a callback that is not connected does nothing: a
        widget can disconnect on close whatever it managed to connect.
        """
        if callback is None:
            self._callbacks.clear()
        elif callback in self._callbacks:
            self._callbacks.remove(callback)

    def emit(self, value: Any = None) -> None:
        """Call every connected callback with ``value`` (unless blocked)."""
        if self._blocked:
            return
        # A copy: a callback may disconnect itself (or connect another).
        for callback in list(self._callbacks):
            if callback not in self._muted:
                callback(value)

    @property
    def is_blocked(self) -> bool:
        return self._blocked > 0

    @contextmanager
    def blocked(self, callback: Callback | None = None) -> Iterator[None]:
        """Inside the ``with`` block, skip ``callback`` (every callback when None).

        A widget writing its value back to the state blocks its own handler,
        so the others hear the change and it does not echo.  Nestable;
        nothing is queued for later.
        """
        if callback is None:
            self._blocked += 1
        else:
            self._muted[callback] = self._muted.get(callback, 0) + 1
        try:
            yield
        finally:
            if callback is None:
                self._blocked -= 1
            elif self._muted[callback] > 1:
                self._muted[callback] -= 1
            else:
                del self._muted[callback]


class Events:
    """A :class:`Signal` per field, as attributes: ``events.body.connect(cb)``.

    Parameters
    ----------
    *names : str
        The fields; each becomes an attribute holding its signal.
    """

    def __init__(self, *names: str):
        self._names = tuple(names)
        for name in names:
            setattr(self, name, Signal(name))

    def __iter__(self) -> Iterator[Signal]:
        return (getattr(self, n) for n in self._names)

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    def connect(self, **handlers: Callback) -> Callable[[], None]:
        """Connect each handler to its field (``model=on_model, units=on_units``).

        Returns
        -------
        callable
            Disconnects exactly these handlers from these fields: a widget
            keeps it as its ``unbind``, so what it connects and what it
            disconnects are one list.
        """
        pairs = [(getattr(self, name), handler) for name, handler in handlers.items()]
        for signal, handler in pairs:
            signal.connect(handler)

        def unbind() -> None:
            for signal, handler in pairs:
                signal.disconnect(handler)
        return unbind

    def disconnect(self, callback: Callback | None = None) -> None:
        """Disconnect ``callback`` from every field (everything when None)."""
        for signal in self:
            signal.disconnect(callback)

    @contextmanager
    def blocked(self) -> Iterator[None]:
        """Block every field's signal inside the ``with`` block."""
        with ExitStack() as stack:
            for signal in self:
                stack.enter_context(signal.blocked())
            yield
