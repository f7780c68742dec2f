"""How many threads torch trains with: chosen, not inherited.

The dynamics network is small (a 30-unit, 2-layer RNN and 30-unit branches, batches of 64): each
operation is too short for torch's intra-op thread pool to pay for its synchronisation. Measured on
this project's 2-core machine at the paper's size (``benchmarks/bench_train.py``, 1 epoch per
stage, quiet machine): 2 threads 1.60 / 3.74 / 8.37 s per epoch (ae / single / full), 1 thread
0.85 / 0.57 / 3.06 s: one thread is 2-6x faster, and unlike the pool it does not collapse when
another process is busy (the pool's threads wait on each other while one is descheduled). So
training uses :data:`TRAIN_THREADS` unless told otherwise; 0 means torch's own default.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

#: Threads of a training run (see the module docstring).
TRAIN_THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[int]:
    """Run the block with ``n`` torch intra-op threads (None: :data:`TRAIN_THREADS`; 0: torch's
    default); the previous count is restored afterwards."""
    import torch

    before = torch.get_num_threads()
    n = TRAIN_THREADS if n is None else n
    if n < 0:
        raise ValueError(f"threads = {n}: must be 0 (torch's default) or positive")
    if n:
        torch.set_num_threads(n)
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
