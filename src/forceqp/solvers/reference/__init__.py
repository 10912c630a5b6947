"""The ``reference`` backend: an exact, certified solver of the step QP (3.10), built for its
structure (dual semismooth Newton on the m equality multipliers, KKT certificate,
least-squares compromise when the equality misses the box).

Modules: :mod:`.workspace` (named preallocated arrays, the kernels' code set),
:mod:`.dual_newton`, :mod:`.householder` (small dense QR), :mod:`.least_squares` (stage 1
bounded least squares, stage 2 the QP on A x = A x₁), :mod:`.certificate` (the one KKT
certificate), :mod:`.step` (one control step, compiled), :mod:`.dense` (the dense-P path: a
dual active set on the Cholesky-transformed problem), :mod:`.answers` (the certificate and the
compromise for any P, outside the loop), :mod:`.backend`.

The kernels are compiled by numba on first use and cached on disk (``cache=True``). numba's
cache of a kernel does not notice edits to the kernels it calls in other modules: after
editing one of these modules, delete the cached files (``*.nbi``, ``*.nbc`` under
``__pycache__``) before measuring or testing.
"""

from .backend import ReferenceBackend
from .answers import kkt_certificate, least_squares_in_box

__all__ = ["ReferenceBackend", "kkt_certificate", "least_squares_in_box"]
