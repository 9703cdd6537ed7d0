"""The lifecycle base of the driver nodes."""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn


class ReleasingLifecycleNode(LifecycleNode):
    """A driver's lifecycle: cleanup, shutdown and error all end in ``_release(label)``.

    Subclasses implement ``_release``: the safe state first, then bus and ROS entities.
    """

    def _release(self, label: str) -> None:
        raise NotImplementedError

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state, close the bus, destroy the ROS entities (back to unconfigured)."""
        self._release("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state and release everything (finalized)."""
        self._release("finalized")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state and release everything (back to unconfigured)."""
        self._release("unconfigured")
        return TransitionCallbackReturn.SUCCESS
