"""Time-exact co-simulation: a :class:`~pam_control.rig.physics.RigModel` on a monotonic clock.

The rig "lives" in wall time: every event (a valve setpoint arriving, an ADC sample being
taken) first advances the model to the event's timestamp and then acts, so a control loop run
against it feels the real latency and jitter of the graph. The model time is
``clock() - epoch``, with ``epoch`` fixed when the wrapper is made. For offline runs in
simulated time use :class:`~pam_control.rig.physics.RigModel` directly.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from pam_control.rig.physics import RigModel


class RealtimeRig:
    """Thread-safe wall-clock wrapper of a :class:`RigModel`.

    Time never goes backwards: an event stamped earlier than the model time (it arrived
    after a later one had already been processed) is applied at the model time and counted in
    :attr:`late_events`, the largest such lateness in :attr:`max_lateness` [s].

    Parameters
    ----------
    model : RigModel
        The rig; its current ``t`` is mapped onto ``clock()`` now.
    clock : callable, optional
        Monotonic clock in seconds (default :func:`time.monotonic`; inject a fake one in
        tests instead of sleeping).
    """

    def __init__(self, model: RigModel, clock: Callable[[], float] = time.monotonic) -> None:
        self._model = model
        self._clock = clock
        self._lock = threading.Lock()
        self.epoch: float = clock() - model.t
        """Clock time [s] at which the model time was zero."""
        self.late_events = 0
        self.max_lateness = 0.0

    @property
    def model(self) -> RigModel:
        """The wrapped model (hold :attr:`lock` while touching it from several threads)."""
        return self._model

    @property
    def lock(self) -> threading.Lock:
        """The lock that serialises every access to the model."""
        return self._lock

    def clock(self) -> float:
        """Read the wrapper's clock [s]."""
        return self._clock()

    def model_time(self, at: float) -> float:
        """Model time [s] of clock time ``at`` [s]."""
        return at - self.epoch

    def _advance(self, at: float | None) -> None:
        t = self.model_time(self._clock() if at is None else float(at))
        lateness = self._model.t - t
        if lateness > 0.0:
            self.late_events += 1
            if lateness > self.max_lateness:
                self.max_lateness = lateness
            return
        self._model.advance_to(t)

    def advance(self, at: float | None = None) -> float:
        """Advance the model to clock time ``at`` (default: now); return the model time [s]."""
        with self._lock:
            self._advance(at)
            return self._model.t

    def set_valve_setpoints(self, p1: float, p2: float, at: float | None = None) -> None:
        """Apply regulator setpoints [Pa] that arrived at clock time ``at`` (default: now)."""
        with self._lock:
            self._advance(at)
            self._model.set_valve_setpoints(p1, p2)

    def sample_adc(self, at: float | None = None) -> int:
        """Potentiometer counts sampled at clock time ``at`` (default: now)."""
        with self._lock:
            self._advance(at)
            return self._model.sample_adc()

    def measured_pressures(self, at: float | None = None) -> tuple[float, float]:
        """Regulator outlet pressure sensors [Pa] at clock time ``at`` (default: now)."""
        with self._lock:
            self._advance(at)
            return self._model.measured_pressures()

    def set_load(self, mass_kg: float, at: float | None = None) -> None:
        """Attach a load of ``mass_kg`` [kg] at clock time ``at`` (default: now)."""
        with self._lock:
            self._advance(at)
            self._model.set_load(mass_kg)

    def true_state(self, at: float | None = None) -> dict[str, float | int | bool]:
        """Return the true state (see :meth:`RigModel.true_state`) at ``at`` (default: now).

        Adds ``late_events`` and ``max_lateness`` [s].
        """
        with self._lock:
            self._advance(at)
            state = self._model.true_state()
            state["late_events"] = self.late_events
            state["max_lateness"] = self.max_lateness
            return state


__all__ = ["RealtimeRig"]
