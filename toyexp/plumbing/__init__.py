"""Running, recording and checking experiments, for every command of the project (``python -m
toyexp``, ``python -m minipusht``, ``python -m theory``): the one job runner of every sweep
(``sweep``; on a dask cluster, ``cluster``), the argument types and the Ctrl-C top level of
every command line (``cli``), the atomic writes and results-folder lock every file goes through
(``files``), the CSV tables and ``run.txt`` records (``records``), and the claims registry the
README's claims table is generated from (``claims``, its rows in ``claims_list``).
"""
