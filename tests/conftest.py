"""Shared fixtures of the test suite (the tree mirrors the package: control, plants, robots,
solvers, adaptation, scenario, loop, bench, and end-to-end runs in e2e/)."""

from __future__ import annotations

import pytest

from forceqp.scenario import load_scenario


@pytest.fixture(scope="session")
def circle():
    """The chapter's ``circle`` scenario, loaded once per session (a frozen value: tests derive
    variants with ``dataclasses.replace`` or ``with_overrides``, never edit it)."""
    return load_scenario("circle")
