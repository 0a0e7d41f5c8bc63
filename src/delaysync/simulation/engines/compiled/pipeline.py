"""Deep chains on two cores: a serial run of levels (a path) pipelined in time blocks.

A path has no subtree parallelism, but agent i + 1 needs agent i's outputs only up to the end of
the block it runs: the first half of the agents runs block b + 1 while the second half runs block
b (:func:`run_pipelined`). Every agent does exactly what the serial run does, in the same order,
so the results are the same bits.
"""

from __future__ import annotations

import threading

import numpy as np

__all__ = ["PIPELINE_MIN_AGENTS", "PIPELINE_MIN_BLOCKS", "PIPELINE_SLACK", "pipeline_split", "run_pipelined"]

#: a serial levels schedule is pipelined over two threads from this many agents and time blocks on
PIPELINE_MIN_AGENTS = 64
PIPELINE_MIN_BLOCKS = 4
#: blocks the first half of a pipelined chain may run ahead of the second (rings of D + (s + 1)·B):
#: more slack rides out descheduling on a shared machine, but in the same memory it shortens the
#: blocks, and each block costs every agent a state load/store (s = 3: +16% CPU on deep_path.toml)
PIPELINE_SLACK = 1


def pipeline_split(gid, groups) -> int:
    """Position splitting a serial run into two halves of equal work (state sizes as the cost of an agent)."""
    cost = np.asarray([g.agent.n + g.controller.nc for g in groups], np.float64)[gid]
    c = np.cumsum(cost)
    return int(np.clip(np.searchsorted(c, c[-1] / 2), 1, gid.size - 1))


def run_pipelined(
    run_range, split: int, N: int, T: int, B: int, progress=None, slack: int = 1, k0: int = 0
) -> np.ndarray:
    """Agents [0, split) and [split, N) on two threads, in time blocks of B steps from k0, the first ahead.

    The second half runs block b once the first has finished it (its parents' outputs up to the
    block's end are then written); the first starts block b only once the second has finished
    block b − slack − 1, so with rings of D + (slack + 1)·B slots nothing the second half still
    reads is overwritten. ``run_range(a0, a1, t0, t1, cm)`` runs agents [a0, a1) over the steps
    [t0, t1), their per-step largest error into ``cm[0]``. A few blocks of slack keep both threads
    busy when the machine is shared and one of them is briefly descheduled. The kernels release the GIL, so the two
    threads run at once. Returns the per-step maximum error (−1 where no agent has one).
    """
    nb = -(-(T + 1 - k0) // B)
    done = [-1, -1]
    failed: list = []
    cond = threading.Condition()
    maxes = np.full((2, T + 1), -1.0)

    def ready(w: int, b: int) -> bool:
        return bool(failed) or (done[1] >= b - slack - 1 if w == 0 else done[0] >= b)

    def work(w: int) -> None:
        lo, hi = (0, split) if w == 0 else (split, N)
        buf = np.empty((1, B))
        try:
            for b in range(nb):
                with cond:
                    cond.wait_for(lambda b=b: ready(w, b))
                    if failed:
                        return
                t0, t1 = k0 + b * B, min(T + 1, k0 + (b + 1) * B)
                buf.fill(-1.0)
                run_range(lo, hi, t0, t1, buf)
                maxes[w, t0:t1] = buf[0, : t1 - t0]
                with cond:
                    done[w] = b
                    cond.notify_all()
                if w == 1 and progress is not None and t1 <= T:
                    progress(t1 - 1, T)
        except BaseException as exc:  # pragma: no cover - surfaced in the calling thread
            with cond:
                failed.append(exc)
                cond.notify_all()

    th = threading.Thread(target=work, args=(0,), daemon=True)
    th.start()
    work(1)
    th.join()
    if failed:
        raise failed[0]
    return maxes.max(axis=0)
