"""A termination request (SIGTERM) that cannot be lost.

The CLI's SIGTERM handler raises :class:`Terminated` wherever the main thread is, so the
outputs in progress unwind as on Ctrl-C (``atomic_path`` removes its ``.part`` file). Python
runs a signal handler between any two bytecodes, also inside a finaliser (``__del__``, a
weakref callback), where an exception is printed as "Exception ignored" and dropped: the run
would go on and finish as if no signal had come. So the handler also records the request
(:func:`request`), and the streaming loops call :func:`check` after each piece, which raises
it again.
"""

from __future__ import annotations

#: The exit status of the pending request (128 + the signal), None when there is none.
_pending: int | None = None


class Terminated(SystemExit):
    """Raised on a termination request: it unwinds like Ctrl-C; its ``code`` is the exit
    status (128 + the signal)."""


def request(code: int) -> None:
    """Record a termination request with exit status ``code`` and raise it."""
    global _pending
    _pending = code
    raise Terminated(code)


def check() -> None:
    """Raise the pending termination request, if there is one."""
    if _pending is not None:
        raise Terminated(_pending)


def clear() -> None:
    """Forget a request (a command's run is over)."""
    global _pending
    _pending = None
