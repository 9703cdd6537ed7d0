"""The lifecycle base of the driver nodes."""

from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn


class ReleasingLifecycleNode(LifecycleNode):
    """A driver's lifecycle: cleanup, shutdown and error all end in ``_release(label)``.

    Subclasses implement ``_release``: the safe state first, then bus and ROS entities.
    """

    AUTOSTART_RETRY = 1.0
    """Seconds between activation attempts of :meth:`autostart` while the module is missing."""

    def autostart(self) -> None:
        """Configure and activate now; retry a refused configuration or activation.

        A refused configure (the module does not answer SDO yet) or activation (its heartbeat
        not heard yet), e.g. a fake rig process still starting, is tried again every
        :data:`AUTOSTART_RETRY` s while the node is unconfigured or inactive.
        """
        if self._advance():
            return
        from pam_control.nodes.qos import steady_timer

        def retry() -> None:
            if self._state_machine.current_state[1] not in ("unconfigured", "inactive") \
                    or self._advance():
                timer.cancel()

        timer = steady_timer(self, self.AUTOSTART_RETRY, retry)

    def _advance(self) -> bool:
        """Configure (if unconfigured) and activate; True once active."""
        ok = TransitionCallbackReturn.SUCCESS
        if self._state_machine.current_state[1] == "unconfigured" \
                and self.trigger_configure() != ok:
            return False
        return self.trigger_activate() == ok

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
