"""Shared test setup.

The tests train many tiny networks; for those one intra-op thread is fastest, and two threads
contending with another busy process can be tens of times slower.
"""

import torch

torch.set_num_threads(1)
