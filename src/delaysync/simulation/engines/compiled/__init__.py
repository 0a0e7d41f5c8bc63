"""The compiled engine (numba): agent-major kernels generated from the per-agent step.

The step is defined once, in :mod:`delaysync.simulation.engines.step`. Importing this package
imports nothing: :mod:`.memory` (the engine's memory estimate) must load without numba, so that a
numpy run never loads it. The modules:

* :mod:`.engine` — the engine (``NAME``, ``run``, ``prepare``, the scalar one- and two-agent
  kernels over the subtree or levels schedule);
* :mod:`.lanes` and :mod:`.lanes_schedule` — up to eight agents of one model in lock-step (SIMD),
  written with the packed operations of :mod:`.vec4`;
* :mod:`.lane_blocks` — the same lane kernels in time blocks for deep, narrow trees (a chain's
  consecutive agents in one batch), pipelined on two threads;
* :mod:`.links` — the engine on non-ideal links (jitter, loss, joint packets, aligned links);
* :mod:`.schedule` — the processing orders (depth-first subtrees, breadth-first levels);
* :mod:`.pipeline` — a deep chain's levels on two threads;
* :mod:`.common` — numba, the explicit ``fma``, the argument tables the kernels share;
* :mod:`.memory` — block length and bytes, without numba.

Which of them runs: :func:`.engine.run` decides (lane blocks for a deep, narrow tree over a long
horizon; else lanes where the whole-horizon rings fit; else the scalar kernel in time blocks);
non-ideal links go to :mod:`.links` instead (the registry's links variant). The docs' "internals"
page maps a whole ``simulate`` call.
"""
