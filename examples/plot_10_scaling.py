r"""
Scaling with the number of agents
=================================

The simulator's cost is linear in :math:`N \cdot T` and its memory linear in :math:`N` (ring
buffers of length max delay + 1, no :math:`N \times T` arrays unless asked for). This example
times the numpy engine on random trees of growing size with the same designed protocol. The
sizes are kept small so that the documentation builds quickly; the compiled engine (numba, a
core dependency) and :math:`N = 10^6` are in the tutorial :ref:`sphx_glr_auto_tutorials_plot_4_million_agents.py`.
"""

# %%
import time

import matplotlib.pyplot as plt
import numpy as np

import delaysync as ds

s = np.sqrt(3) / 2
agent = ds.Agent([[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]], [[1], [1], [0]], [[1, 0, 1]])
protocol = ds.design(agent)  # DARE gains this time
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])

T = 200
sizes = [100, 300, 1000, 3000, 10000, 30000]
ns_per_step, seconds = [], []
for N in sizes:
    tree = ds.random_tree(N, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=N)
    t0 = time.perf_counter()
    res = ds.simulate(tree, protocol, exo, steps=T, engine="numpy")
    wall = time.perf_counter() - t0
    seconds.append(res.simulate_seconds)
    ns_per_step.append(1e9 * res.simulate_seconds / (N * T))
    print(
        f"N = {N:6d}: simulate {res.simulate_seconds:.3f} s (wall {wall:.3f} s), "
        f"{ns_per_step[-1]:7.1f} ns per agent-step"
    )

# %%
fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
ax0.loglog(sizes, seconds, "o-")
ax0.loglog(sizes, seconds[-1] * np.array(sizes) / sizes[-1], "k:", label="∝ N")
ax0.set(xlabel="N (agents)", ylabel="seconds", title=f"simulate time, T = {T}")
ax1.semilogx(sizes, ns_per_step, "o-")
ax1.set(
    xlabel="N (agents)",
    ylabel="ns per agent-step",
    title="cost per agent-step (numpy engine)",
    ylim=(0, None),
)
for ax in (ax0, ax1):
    ax.grid(True, alpha=0.3, which="both")
ax0.legend()

# %%
# Small networks pay a fixed cost per step (Python overhead), which larger ones amortise; the
# numbers above were measured when this page was built, on whatever machine built it, and vary
# between runs. The horizon here is a timing horizon: deep trees need more steps to settle (the
# sweep's rule is :math:`T = \max_i \kappa_{ir} + 60 + 25\cdot\text{depth}`). On this project's 2-core
# machine the compiled engine runs at about 5–9 ns per agent-step up to N = 10⁶ (README,
# "Performance").
