"""How many threads torch trains with: chosen, not inherited.

The dynamics network is small (a 30-unit, 2-layer RNN and 30-unit branches, batches of 64): each
operation is too short for torch's intra-op thread pool to pay for its synchronisation, and the
pool collapses when another process takes a core (its threads wait on each other while one is
descheduled). Measured on this project's 2-core machine at the paper's size
(``benchmarks/bench_train.py --epochs 1``, extrapolated to 100 epochs per stage), full-stage
seconds per epoch and the extrapolated run:

=================================  ===================  ==================
machine                            torch's 2 threads    1 thread
=================================  ===================  ==================
quiet                              2.61 s, 6.1 min      3.29 s, 7.7 min
a ``cutlab collect`` busy (1 core) 10.61 s, 25.9 min    3.60 s, 7.8 min
the test suite busy                8.37 s, 22.8 min     3.06 s, 7.5 min
=================================  ===================  ==================

Two threads win by a fifth on a quiet machine and lose 3-4x on a busy one; one thread holds its
figure. So training uses :data:`TRAIN_THREADS` unless told otherwise; 0 means torch's own
default.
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
