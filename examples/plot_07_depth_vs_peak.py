r"""
Transient peak against depth: the amplification per hop
=======================================================

Stability does not depend on the tree, but the size of the transient does: a tree is a cascade,
and each hop can amplify its parent's error (:ref:`theory-transients`). Here one protocol — the
paper's Example 1 design — runs on a random recursive tree of 2 000 agents with delays
:math:`\kappa, \hat\kappa` drawn in 1–10, and every agent's peak error
:math:`\max_k \|e_i(k)\|` is plotted against its depth, together with the per-hop growth rate
:math:`\gamma` that delaysync predicts from the model and the protocol alone.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np

import delaysync as ds

s = np.sqrt(3) / 2
A = [[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]]
agent = ds.Agent(A, [[1], [1], [0]], [[1, 0, 1]])
protocol = ds.design(agent, K=[[0.0695, 1.7625, 1.2051]], H=[[1.4327], [0.4143], [0.6993]])
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])

tree = ds.random_tree(2000, delay=[1, 10], protocol_delay=[1, 10], root_delay=2, seed=1)
print(f"depth {tree.depth}, max path delay {tree.path_delays.max()}")

# %%
# Simulate long enough for the deepest agent to settle, keeping every agent's error.
res = ds.simulate(
    tree, protocol, exo, steps=int(tree.path_delays.max()) + 600, record_errors=True, seed=0
)
print(res.message)
peak = np.nanmax(res.errors, axis=0)  # per agent, over k ≥ κ_ir

# %%
# The prediction: γ is the largest spectral radius of one hop's transfer matrix over the
# frequency and the relative phase of the two channels (unit weights: c = 1/3).
amp = ds.hop_amplification(protocol, weights=[1.0])
gamma = amp.growth_rate
equal = amp.growth_rate_equal_delays
print(
    f"per-hop: H∞ norm {amp.hinf:.3g}, growth rate γ = {gamma:.3g}, "
    f"with κ = κ̂ on every link: {equal:.3g}"
)

depth = tree.depths
envelope = np.array([peak[depth == d].max() for d in range(tree.depth + 1)])
d = np.arange(tree.depth + 1)
slope = np.exp(np.polyfit(d[1:], np.log(envelope[1:]), 1)[0])

fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
ax.scatter(
    depth + np.random.default_rng(0).uniform(-0.15, 0.15, depth.size),
    peak,
    s=4,
    alpha=0.4,
    label="agents",
)
ax.semilogy(d, envelope, "k.-", label=f"largest peak per depth (fit: ×{slope:.2g} per hop)")
ax.semilogy(
    d,
    envelope[1] * gamma ** (d - 1.0),
    "g--",
    label=f"predicted growth γ = {gamma:.2g} per hop",
)
ax.set(
    xlabel="depth of the agent",
    ylabel=r"$\max_k \|e_i(k)\|$",
    title="transient peak grows with depth",
)
ax.legend()
ax.grid(True, alpha=0.3)
