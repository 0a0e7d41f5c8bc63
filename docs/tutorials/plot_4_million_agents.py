r"""
A run with a million agents
===========================

Because the design never sees the network, one protocol serves any :math:`N`; the simulator
then has to be fast and lean. Its memory grows with :math:`N` only (ring buffers as long as the
largest delay, plus the recorded agents), never with :math:`N \times T`.

This is the code for :math:`10^6` agents. **To keep the documentation build short, this page
runs it with** :math:`N = 20\,000` — change ``N`` and run it yourself.
"""

# %%
# The code
# --------
# Set ``N = 1_000_000`` for the full run. With the compiled engine (numba, a core dependency)
# it takes about 1–1.5 s of simulation for :math:`T = 200` on a
# 2-core machine, with a peak memory of about 0.45 GB; without numba the numpy engine needs
# about 25 s (≈ 110–120 ns per agent-step, README "Performance").
import time

import numpy as np

import delaysync as ds

N = 20_000  # the page is built with 20 000 agents; the tutorial is about N = 1_000_000

s = np.sqrt(3) / 2
agent = ds.Agent([[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]], [[1], [1], [0]], [[1, 0, 1]])
protocol = ds.design(agent, K=[[0.0695, 1.7625, 1.2051]], H=[[1.4327], [0.4143], [0.6993]])
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])

t0 = time.perf_counter()
tree = ds.random_tree(N, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
print(
    f"tree of {tree.n_agents} agents built in {time.perf_counter() - t0:.2f} s: "
    f"depth {tree.depth}, "
    f"max path delay {tree.path_delays.max()}"
)

# %%
# The horizon
# -----------
# A verdict needs every agent to have an error (:math:`T \ge \max_i \kappa_{ir}`) and time to
# settle after it; the transient travels down the tree hop by hop (:ref:`theory-transients`).
# The sweep's rule is :math:`T = \max_i \kappa_{ir} + 60 + 25 \cdot \mathrm{depth}`.
T = int(tree.path_delays.max()) + 60 + 25 * tree.depth
print("horizon T =", T)

# %%
# Run
# ---
# ``engine="auto"`` (the default) uses the compiled engine when numba can be imported and
# :math:`N (T + 1) \ge 3 \cdot 10^6` (or its kernels are already loaded in the process), else the
# numpy engine; both give the same numbers to
# rounding. Recording only a few agents keeps memory :math:`O(N)`; the error of every agent at
# :math:`T` is always kept. A run whose memory estimate exceeds the available memory is refused
# before anything is allocated (:class:`delaysync.MemoryEstimateError`).
res = ds.simulate(tree, protocol, exo, steps=T, record=[1, 2, N // 2, N], seed=0)
print(
    f"engine {res.engine}: {res.simulate_seconds:.2f} s for {N * T:.3g} agent-steps "
    f"({1e9 * res.simulate_seconds / (N * T):.1f} ns per agent-step)"
)
print(res.message)
print(
    "agents with final error above 1e-9:",
    int(np.sum(res.errors_final > 1e-9)),
    "of",
    res.n_agents,
)

# %%
# For trees this large the figure summarises the tree instead of drawing it.
fig = ds.plot_result(res, tree, title=f"{N} agents on a random recursive tree")

# %%
# From the command line
# ---------------------
# The repository's ``benchmarks/million.toml`` is this network at :math:`N = 10^6`,
# :math:`T = 200` (a timing run: that horizon is shorter than the settling of the deepest
# agents, so its verdict is "not synchronized")::
#
#     delaysync run benchmarks/million.toml --json --quiet
#
# ``simulate_seconds`` in the JSON is the simulation alone; ``setup_seconds`` (JIT loading,
# scheduling, first touch of the buffers) is reported apart. For a verdict at this size set
# ``steps`` by the rule above.
