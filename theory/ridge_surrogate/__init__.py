"""The linear ridge surrogate of MIP (paper appendix "Regularization does not account for manifold
adherence", label ``app:reg``), re-derived and checked. Claims R1 and R2.

Model (paper, "Setup"): ``a = Theta* o + eta``, ``w = c1 a + c2 z`` with ``o``, ``eta``, ``z``
independent, zero mean, covariances ``Sigma_o``, ``Sigma_eta``, ``Sigma_z``; predictor
``a_hat = B o + C w``. The first stage penalises B (``sec:ridge o to a``), the second C
(``sec:ridge a to a``); the surrogate's output is ``Phi = B2 + c1 C2 B1``.

Modules, in the order of the appendix's argument:

* :mod:`~theory.ridge_surrogate.symbolic` -- the isotropic closed forms derived again with sympy
  from the population objective, against the printed ones (normal equations, (i), (ii), B, C,
  ``eq:shrink factor``, ``eq:singular value of Phi``, ``eq:phi shrink``, special cases), and R2's
  range and monotonicity statements in signed form.
* :mod:`~theory.ridge_surrogate.problems` -- the ridge problems for general covariances: second
  moments of the generative model, a direct solve of the normal equations, the printed block
  solutions, the composed map, MIP's own first pass, and the figures' data.
* :mod:`~theory.ridge_surrogate.monte_carlo` -- sample fits of both regressions and their
  first-order sampling spread.
* :mod:`~theory.ridge_surrogate.checks` -- the R1/R2 check rows of ``python -m theory``.

Every public name of these modules is re-exported here, so ``from theory import ridge_surrogate
as rs`` reaches all of them as ``rs.<name>``. The verdict on each statement is in
``theory/results/README.md``.
"""

# The package's namespace is the union of its modules' public names.
from theory.ridge_surrogate.checks import *  # noqa: F403
from theory.ridge_surrogate.monte_carlo import *  # noqa: F403
from theory.ridge_surrogate.problems import *  # noqa: F403
from theory.ridge_surrogate.symbolic import *  # noqa: F403
