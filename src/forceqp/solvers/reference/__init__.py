"""The ``reference`` backend: an exact, certified solver of the step QP (3.10), built for its
structure (dual semismooth Newton on the m equality multipliers, KKT certificate,
least-squares compromise when the equality misses the box).

Modules: :mod:`.workspace` (named preallocated arrays, the kernels' code set),
:mod:`.dual_newton`, :mod:`.householder` (small dense QR), :mod:`.least_squares` (stage 1
bounded least squares, stage 2 the QP on A x = A x₁), :mod:`.certificate` (the one KKT
certificate), :mod:`.step` (one control step, compiled), :mod:`.backend`.
"""

from .backend import ReferenceBackend
from .certificate import kkt_certificate
from .least_squares import least_squares_in_box

__all__ = ["ReferenceBackend", "kkt_certificate", "least_squares_in_box"]
