"""One math-library thread per evaluation worker, unless the user says otherwise.

Learned controllers (torch) use OpenMP threads for their forward passes. With torch's default
(one thread per core) on this project's 2-core machines, anything else running beside it makes
the threads wait on each other for cores they do not get: measured side by side at load ~4, a
batch-32 learner update ran 1.6-2.2 /s with two threads and 13-14 /s with one (README,
"Training"); an evaluation of the shipped ensemble stalled the same way. Evaluation runs one
worker per core already, so each worker gets one thread.

:func:`one_thread_per_worker` sets ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` to 1 where they are
not set (worker processes inherit them), and, if torch is already imported in this process,
its intra-op threads too. It never imports torch (herd_sim does not depend on it).
"""

from __future__ import annotations

import os
import sys

VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_thread_per_worker() -> int:
    """Apply the policy above; returns the thread count in force (a user's setting is kept)."""
    for name in VARIABLES:
        os.environ.setdefault(name, "1")
    try:
        threads = max(1, int(os.environ["OMP_NUM_THREADS"]))
    except ValueError:
        threads = 1
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)
    return threads
