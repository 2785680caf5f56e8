"""toyexp: the paper's toy experiments, and the home of what the whole project shares.

- ``toyexp.gcp``: the generative-control-policy library (every objective as one file, the
  shared networks, the one training loop ``fit``) that Push-T, the tutorial and the toys train
  through;
- ``toyexp.plumbing``: running, recording and checking experiments (sweeps, result files, the
  command-line top level, the claims registry), for every command of the project;
- here: the toy tasks (``tasks/``), their runner and report (``python -m toyexp``), the
  population optima (``python -m toyexp.population``) and the speed bench (``python -m
  toyexp.bench``).
"""
