"""The nodes' steady timers (``pam_control.nodes.qos.steady_timer``), rclpy in-process."""

from __future__ import annotations

import inspect
import time
from typing import Any

import pytest


class _Counter:
    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def tick(self, *args: Any) -> None:
        self.calls.append(args)


def test_timer_callback_presets_an_empty_signature_and_calls_through() -> None:
    from pam_control.nodes.qos import timer_callback

    counter = _Counter()
    cb = timer_callback(counter.tick)
    # rclpy's executors look the signature up at every call: preset, it is returned as is
    assert inspect.signature(cb) is inspect.signature(cb)
    assert not inspect.signature(cb).parameters
    assert cb.__name__ == "tick"
    cb()
    assert counter.calls == [()]

    def fails() -> None:
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        timer_callback(fails)()


@pytest.mark.parametrize("kind", ["events", "single"])
def test_steady_timer_fires_without_arguments_and_starts_cancelled_on_request(
        ros_context: Any, kind: str) -> None:
    import rclpy

    from pam_control.nodes.qos import steady_timer
    from pam_control.nodes.runtime import make_executor

    node = rclpy.create_node("timers", context=ros_context)
    executor = make_executor(kind, ros_context)
    executor.add_node(node)
    running, held = _Counter(), _Counter()
    steady_timer(node, 0.005, running.tick)
    later = steady_timer(node, 0.005, held.tick, autostart=False)
    try:
        deadline = time.monotonic() + 5.0
        while len(running.calls) < 5 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(running.calls) >= 5
        assert set(running.calls) == {()}  # no TimerInfo handed to the callback
        assert held.calls == []  # created cancelled
        later.reset()
        deadline = time.monotonic() + 5.0
        while not held.calls and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert held.calls and set(held.calls) == {()}
    finally:
        executor.shutdown()
        node.destroy_node()
