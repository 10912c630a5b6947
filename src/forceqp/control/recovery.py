"""The controller's contact state and the recovery from a lost contact.

States (trace column ``contact_state``): 0 approach (no contact yet), 1 contact, 2 search,
3 landing (only with a guarded approach).

* A reading above the contact threshold F_c = max(CONTACT_MIN_N, CONTACT_FRACTION·|F_d|) is a
  contact: approach → contact, search → contact (the contact has returned).
* The controller believes it is in contact in state 1, or when the tool penetrates the believed
  surface (s > 0 on it). When the reading stays at or below F_c for longer than the timeout
  while it believes so, the contact is lost (the surface moved, or it is not where it was
  believed to be): contact/approach → search. While searching the controller moves along −n
  at the search speed (:mod:`forceqp.control.admittance`), the tangential motion unchanged.
* A non-finite reading carries no information: the state and the timer are left as they are.

On the return of the contact the controller moves its believed surface to where the contact
returned (:meth:`forceqp.control.controller.Controller.step`); with the old belief (3.9) would
read the new contact as centimetres of penetration and pull away.

The threshold sits well above a force sensor's noise and well below any desired force.
Recovery is on by default for every adaptation law but the chapter's (``[controller]
contact_recovery``, default: ``adaptation != "chapter"``): the chapter's loop has no recovery,
and its scenarios keep their results (with a lagging backend the tool can lose the contact
there). With recovery off the timeout never expires and the state stays 0 or 1.

Guarded approach (``[controller] approach_speed`` v_a set; unset, the states and the
admittance are the chapter's): in approach the normal rate of (3.9) is limited to |ṡ_r| ≤ v_a;
a reading above F_c in approach or search starts a landing (state 3): for ``force_ramp_time``
T seconds the force reference ramps from that reading F₀ to F_d,

    F_ref(τ) = F₀ + (F_d − F₀) min(1, τ/T)      (τ: time since the landing started),

with |ṡ_r| ≤ v_a still; then the state is contact (F_ref = F_d, no rate limit). A landing
counts as contact for the loss timer.
"""

from __future__ import annotations

import math

APPROACH, CONTACT, SEARCH, LANDING = 0, 1, 2, 3

#: Contact threshold: this fraction of the desired force ...
CONTACT_FRACTION = 0.25
#: ... and at least this (N).
CONTACT_MIN_N = 0.5


class ContactRecovery:
    """The contact state machine (module docstring)."""

    def __init__(self, timeout_s: float, search_speed: float, approach_speed: float | None = None,
                 ramp_time: float = 0.2) -> None:
        self.timeout_s = float(timeout_s)
        self.search_speed = float(search_speed)
        self.guarded = approach_speed is not None
        self.approach_speed = math.inf if approach_speed is None else float(approach_speed)
        self.ramp_time = float(ramp_time)
        self.reset()

    def reset(self) -> None:
        self.state = APPROACH
        self.low_s = 0.0  # time the reading has stayed at or below the threshold (s)
        self.land_s = 0.0  # time since the landing started (s)
        self.land_f0 = 0.0  # the reading the landing started from (N)

    @staticmethod
    def threshold(force_d: float) -> float:
        """F_c (N) for the desired force F_d."""
        return max(CONTACT_MIN_N, CONTACT_FRACTION * abs(force_d))

    def update(self, force: float, force_d: float, penetration: float, dt: float) -> bool:
        """Advance by one reading; True when the contact has just returned after a search."""
        if not force == force or force in (float("inf"), float("-inf")):
            return False
        if self.state == LANDING:
            self.land_s += dt
            if self.land_s >= self.ramp_time * (1.0 - 1e-9):
                self.state = CONTACT
        if force > self.threshold(force_d):
            self.low_s = 0.0
            resumed = self.state == SEARCH
            if self.guarded and self.state in (APPROACH, SEARCH):
                self.state, self.land_s, self.land_f0 = LANDING, 0.0, force
            elif self.state != LANDING:
                self.state = CONTACT
            return resumed
        if self.state in (CONTACT, LANDING) or (self.state == APPROACH and penetration > 0.0):
            self.low_s += dt
            if self.low_s > self.timeout_s * (1.0 + 1e-9):  # (sums of dt carry rounding)
                self.state = SEARCH
                self.low_s = 0.0
        elif self.state == APPROACH:  # above the believed surface: still approaching
            self.low_s = 0.0
        return False

    def force_reference(self, force_d: float) -> float:
        """F_ref (N): the landing's ramp (module docstring), else F_d."""
        if self.state != LANDING:
            return force_d
        return self.land_f0 + (force_d - self.land_f0) * min(1.0, self.land_s / self.ramp_time)

    @property
    def rate_limit(self) -> float:
        """The limit v_a on |ṡ_r| (m/s) in approach and landing with a guarded approach, else inf."""
        return self.approach_speed if self.state in (APPROACH, LANDING) else math.inf

    @property
    def search_rate(self) -> float:
        """ṡ_r while searching (m/s), else 0 (the admittance's own)."""
        return self.search_speed if self.state == SEARCH else 0.0
