"""The sqrt(1 + 1/kappa) Lipschitz bound on the flow map (paper appendix "Theoretical analysis of
GCP's expressivity", label ``app:theory``; Theorem ``thm:informal`` in the main text). Claim E2.

Notation: source a_0 ~ N(0, I), target a_1 ~ a|o, interpolant I_t = (1 - t) a_0 + t a_1
(alpha_t = 1 - t is the noise coefficient, beta_t = t), velocity b*_t(x|o) = E[a_1 - a_0 | I_t = x],
flow map Phi_{s,t}, M_t = d/do Phi_{0,t}, A_t = d/dx b*_t, E_t = d/do b*_t along the trajectory,
Lambda_{s,t} = d/dx Phi_{s,t}; kappa is the strong log-concavity constant of a|o (for a Gaussian,
1 / lambda_max(Sigma)); f(kappa, t) = (t - kappa (1 - t)) / (kappa (1 - t)^2 + t^2) is the
contraction rate of Theorem ``thm:Max Daniel`` for this interpolant, and
weight(s, t) = sqrt((kappa (1-t)^2 + t^2) / (kappa (1-s)^2 + s^2)) the weight of ``thm:lipschitz``.

Modules, in the order of the appendix's argument:

* :mod:`~theory.lipschitz_bound.closed_forms` -- f, the weight, sqrt(1 + 1/kappa), and the exact
  (sympy) statements for a scalar Gaussian target.
* :mod:`~theory.lipschitz_bound.gaussian` -- Gaussian targets: field, Jacobians, exact flow map,
  M_t and Lambda_{s,t}.
* :mod:`~theory.lipschitz_bound.mixture` -- kappa-log-concave and bimodal mixtures in one
  dimension, with their exact flow maps.
* :mod:`~theory.lipschitz_bound.numerics` -- RK4 for the flow, the sensitivity ODE and
  Lambda_{s,t}; norms, Simpson integrals, Richardson tolerances; the theorem's bound terms.
* :mod:`~theory.lipschitz_bound.grid` -- the sizes, and the Gaussian and mixture grids integrated
  once for all the checks.
* :mod:`~theory.lipschitz_bound.lemmas` -- one check per supporting lemma (sensitivity ODE,
  Lambda_{s,t}, M_t = int Lambda E, ``lemma: Lambda bound``, ``thm:Max Daniel``,
  ``lemma:avg velocity bound`` and its corrected form).
* :mod:`~theory.lipschitz_bound.theorem` -- one check each for ``thm:lipschitz``, its equality
  case, ``eq:holder`` and ``thm:informal``; the Hoelder step; the bounds' tightness.
* :mod:`~theory.lipschitz_bound.mixture_checks` -- the statements on the mixtures, and the bimodal
  target outside the hypothesis.
* :mod:`~theory.lipschitz_bound.checks` -- every E2 row of ``python -m theory``, in order.

Every public name of these modules is re-exported here, so ``from theory import lipschitz_bound
as lb`` reaches all of them as ``lb.<name>``. The verdict on each statement is in
``theory/results/README.md``.
"""

# The package's namespace is the union of its modules' public names.
from theory.lipschitz_bound.checks import *  # noqa: F403
from theory.lipschitz_bound.closed_forms import *  # noqa: F403
from theory.lipschitz_bound.gaussian import *  # noqa: F403
from theory.lipschitz_bound.grid import *  # noqa: F403
from theory.lipschitz_bound.lemmas import *  # noqa: F403
from theory.lipschitz_bound.mixture import *  # noqa: F403
from theory.lipschitz_bound.mixture_checks import *  # noqa: F403
from theory.lipschitz_bound.numerics import *  # noqa: F403
from theory.lipschitz_bound.theorem import *  # noqa: F403
