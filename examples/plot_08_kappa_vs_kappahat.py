r"""
Equal or unequal delays on the two channels: κ = κ̂ against κ ≠ κ̂
==================================================================

In the paper's per-agent error system (34), the parent's state error reaches the child through
the factor :math:`1 - e^{j\omega(\kappa_{ij} - \hat\kappa_{ij})}`, which vanishes when the output
and the protocol channel of a link have the same delay. On a path of 16 agents the same
protocol is run three times: every link with :math:`\kappa = \hat\kappa = 3`, with
:math:`(\kappa, \hat\kappa) = (3, 1)` and with :math:`(1, 3)`. The path delay of agent
:math:`i` differs between the runs, so the errors are compared by depth.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np

import delaysync as ds

s = np.sqrt(3) / 2
agent = ds.Agent([[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]], [[1], [1], [0]], [[1, 0, 1]])
protocol = ds.design(agent, K=[[0.0695, 1.7625, 1.2051]], H=[[1.4327], [0.4143], [0.6993]])
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])

amp = ds.hop_amplification(protocol, weights=[1.0])
print(
    f"predicted per-hop growth: κ ≠ κ̂ up to {amp.growth_rate:.3g}, "
    f"κ = κ̂ {amp.growth_rate_equal_delays:.3g}"
)

# %%
# Same initial states in the three runs (seed 0); the path is 1 → 2 → … → 16.
runs = {"κ = κ̂ = 3": (3, 3), "κ = 3, κ̂ = 1": (3, 1), "κ = 1, κ̂ = 3": (1, 3)}
fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
for (label, (kap, kap_hat)), color in zip(runs.items(), ["tab:green", "tab:red", "tab:purple"]):
    tree = ds.path_tree(16, delay=kap, protocol_delay=kap_hat, root_delay=2)
    res = ds.simulate(tree, protocol, exo, steps=900, record_errors=True, seed=0)
    peak = np.nanmax(res.errors, axis=0)
    print(f"{label}: {res.message}; peak at depth 15 = {peak[-1]:.3g}")
    ax0.semilogy(tree.depths, peak, "o-", color=color, ms=3, label=label)
    ax1.semilogy(np.maximum(res.max_error, 1e-17), color=color, lw=1, label=label)
ax0.set(xlabel="depth", ylabel=r"$\max_k \|e_i(k)\|$", title="peak error along the path")
ax1.axhline(res.bound, color="k", ls=":", lw=1, label="tolerance bound")
ax1.set(xlabel="k", ylabel=r"$\max_i \|e_i(k)\|$", title="largest error over all agents")
for ax in (ax0, ax1):
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)

# %%
# With equal delays the peak barely grows along the path; with unequal ones it grows
# geometrically, at a rate bounded by the predicted γ. Either way every agent converges: the
# certificate (the spectral radius of the cascade) is the same for all three runs.
