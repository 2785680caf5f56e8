"""``python -m toyexp``: for now, the population-optimum demo of every objective (T1-T4)."""

from .population import main

main()
