"""The control core: from a sensed state to a joint-velocity command (§3.3), knowing no file
format, no plant and no scenario.

- :mod:`.config` — :class:`ControllerConfig`, the controller's typed gains, law and ranges;
- :mod:`.trajectory` — desired paths x_d(t) and force profiles F_d(t);
- :mod:`.admittance` — the reference velocity ẋ̂_r (3.9);
- :mod:`.bounds` — the escape-velocity box (§3.3.1);
- :mod:`.problem` — the step QP (3.10) as a ``qpsolvers.Problem``, written in place;
- :mod:`.recovery` — the contact state (approach, contact, search);
- :mod:`.record` — :class:`StepRecord`, what one step did besides ω;
- :mod:`.controller` — :class:`Controller`, the composition of one control period.
"""

from __future__ import annotations

from .config import ControllerConfig
from .controller import Controller
from .record import StepRecord

__all__ = ["Controller", "ControllerConfig", "StepRecord"]
