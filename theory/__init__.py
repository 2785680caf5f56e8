"""The paper's theory, verified numerically.

* :mod:`theory.ridge_surrogate` -- the linear ridge surrogate of MIP (appendix "Regularization
  does not account for manifold adherence"; claims R1, R2).
* :mod:`theory.lipschitz_bound` -- the sqrt(1 + 1/kappa) Lipschitz bound of the flow map on
  kappa-log-concave targets (appendix "Theoretical analysis of GCP's expressivity"; claim E2).
* :mod:`theory.check_table` -- the check records and their text table; :mod:`theory.plots` --
  the figures.

``python -m theory`` runs everything and writes to ``outputs/theory/`` (``--help``); the committed
results in ``theory/results/`` are regenerated with ``--out theory/results``.
"""
