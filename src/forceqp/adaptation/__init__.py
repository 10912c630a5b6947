"""Adaptation laws, outside any solver and shared by every backend (a registry, like the
backends'): each law estimates the interaction parameters Ŵ from the force reading and the
kinematic parameters p̂ from the measured task velocity (:mod:`forceqp.adaptation.base`).

>>> from forceqp import adaptation
>>> sorted(adaptation.available())
['chapter', 'normalized', 'rls']

``chapter`` is (3.11c, d) as printed (with the measured η), the default of every scenario;
``normalized`` the normalised gradient; ``rls`` recursive least squares with forgetting and a
bounded covariance. A scenario selects one with ``[controller] adaptation``; the same law
runs for Ŵ and for p̂. Each :class:`Law` carries how the controller treats it
(``printed_admittance``, ``recovers_contact``).
"""

from __future__ import annotations

from ..errors import UnknownNameError
from .base import ForceLaw, Law, LawGains, ParamLaw
from .chapter import (ChapterForce, ChapterParams, ForceAdaptation, LengthAdaptation, force_flow,
                      gradient_flow, length_flow)
from .normalized import NormalizedForce, NormalizedParams
from .rls import RlsForce, RlsParams

LAWS: dict[str, Law] = {
    law.name: law
    for law in (
        Law("chapter", "the chapter's gradient laws (3.11c, d), exact flow per step (default)",
            ChapterForce, ChapterParams, printed_admittance=True, recovers_contact=False),
        Law("normalized", "normalised gradient, Γηe/(1 + T ηᵀΓη): rate bounded by 1/T whatever "
            "the scale of η", NormalizedForce, NormalizedParams),
        Law("rls", "recursive least squares, forgetting over a memory time, covariance bounded "
            "by P0, reset on a contact change", RlsForce, RlsParams),
    )
}

DEFAULT = "chapter"


def available() -> dict[str, str]:
    """Law names → one-line descriptions (for ``forceqp laws``)."""
    return {name: law.description for name, law in LAWS.items()}


def get(name: str) -> Law:
    """The law registered as ``name`` (:class:`~forceqp.errors.UnknownNameError` listing the
    names otherwise)."""
    try:
        return LAWS[name]
    except KeyError:
        raise UnknownNameError("adaptation law", name, LAWS) from None


__all__ = ["ForceLaw", "ParamLaw", "Law", "LawGains", "LAWS", "DEFAULT", "available", "get",
           "ChapterForce", "ChapterParams", "NormalizedForce", "NormalizedParams",
           "RlsForce", "RlsParams", "ForceAdaptation", "LengthAdaptation", "force_flow",
           "gradient_flow", "length_flow"]
