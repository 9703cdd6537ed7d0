"""Stop signals (SIGINT from Ctrl-C, SIGTERM from a process manager) for plain-Python loops.

No rclpy: offline experiments, ``identify --offline`` and the benchmarks use it, and the
graph's spin loops (:func:`pam_control.launcher.graph.spin_once`) raise the same
``KeyboardInterrupt("signal N")``, so every entry point reports a stop the same way: one line
and exit code 128 + N, never a traceback.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["STOP_SIGNALS", "deferred_stops", "raise_stop", "stop_raises", "stop_signal_of"]

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop a run."""


def raise_stop(signum: int, frame: Any) -> None:
    """Signal handler for plain-Python loops (no executor): raise the stop at once.

    Raises
    ------
    KeyboardInterrupt
        With the text ``signal N`` that :func:`stop_signal_of` reads.
    """
    raise KeyboardInterrupt(f"signal {signum}")


def stop_signal_of(exc: BaseException) -> int:
    """Return the number of the signal behind a stop's ``KeyboardInterrupt``.

    :func:`raise_stop` and the graph's ``spin_once`` raise it with the text ``signal N``;
    Python's own Ctrl-C handler gives no text: SIGINT.
    """
    text = str(exc)
    if text.startswith("signal ") and text[7:].isdigit():
        return int(text[7:])
    return int(signal.SIGINT)


@contextmanager
def stop_raises() -> Iterator[None]:
    """SIGINT and SIGTERM raise :func:`raise_stop`'s ``KeyboardInterrupt`` inside the block.

    The previous handlers are restored after it (main thread only, as for any handler).
    """
    previous = {s: signal.signal(s, raise_stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


@contextmanager
def deferred_stops() -> Iterator[list[int]]:
    """Inside the block SIGINT and SIGTERM are only recorded, in the yielded list.

    For work that must not be cut in half (writing a result's files); the caller acts on the
    list after the block. The previous handlers are restored after it.
    """
    arrived: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: arrived.append(signum))
                for s in STOP_SIGNALS}
    try:
        yield arrived
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
