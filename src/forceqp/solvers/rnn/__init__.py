"""The chapter's recurrent neural network (eqs. 3.8, 3.11a,b) as per-step backends.

- :mod:`.network`: the vector field (*) of (3.11a,b), its projection π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)),
  the box hull and λ clamp, the outputs (residuals, duals) of a state; for a dense P the
  projection network (**) with its equilibrium and Lyapunov argument;
- :mod:`.integrators`: one function per time integrator of (*) and of (**) over a control
  period (exponential midpoint, exponential Euler, Euler, RK4) and the ``rnn`` kernel entry;
- :mod:`.converged`: the network run to its fixed point in (preconditioned) pseudo-time;
- :mod:`.workspace`: the one preallocated workspace array (state, settings, scratch, outputs),
  its parts named;
- :mod:`.backend`: :class:`RNNBackend` (``rnn``) and :class:`RNNConvergedBackend`
  (``rnn-converged``).

The kernels are compiled with ``cache=True``; numba keys a cached kernel on its own source
file only, so after editing one module here (or :mod:`forceqp.solvers.check`) delete this
package's ``__pycache__`` before trusting a run: the callers in other files are not recompiled.
"""

from .backend import H_OVER_EPS, RNNBackend, RNNConvergedBackend
from .integrators import INTEGRATORS

__all__ = ["H_OVER_EPS", "INTEGRATORS", "RNNBackend", "RNNConvergedBackend"]
