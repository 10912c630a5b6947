"""Every backend in the closed loop: the circle scenario runs to the end with each, and the
RNN's default sub-stepping is converged on a closed-loop trace."""

import numpy as np
import pytest

import forceqp
from forceqp import solvers

TH = [f"theta_{i}" for i in range(1, 8)]
BOUNDED = ["reference", "osqp", "proxqp", "clarabel", "rnn", "qpsolvers:daqp",
           "qpsolvers:quadprog", "qpsolvers:piqp"]


@pytest.mark.parametrize("name", BOUNDED + ["pjmi"])
def test_circle_runs_to_the_end(name):
    assert name in solvers.available(), f"backend {name} is not installed"
    trace = forceqp.simulate("circle", solver=name)
    assert len(trace) == 20000 and not trace.attrs["diverged"]
    assert np.isfinite(trace[TH].to_numpy()).all()
    if name in BOUNDED:
        # every bound kept at every step (QP backends through the fallback where needed)
        assert trace["angle_violation"].max() <= 1e-6
        assert trace["velocity_violation"].max() <= 1e-6
        steady = trace["t"] >= 2.0
        err = np.hypot(trace.x - trace.x_d, trace.y - trace.y_d)[steady]
        assert err.max() < 5e-3, err.max()


def test_rnn_default_substep_is_converged_in_closed_loop():
    """Halving the RNN's sub-step changes a 10 s circle trace by < 1e-6 rad."""
    default = solvers.make("rnn")
    a = forceqp.simulate("circle", solver="rnn", duration=10.0)
    b = forceqp.simulate("circle", solver="rnn", duration=10.0,
                         settings={"substeps": 2 * default.substeps})
    diff = np.abs(a[TH].to_numpy() - b[TH].to_numpy()).max()
    assert diff < 1e-6, diff
