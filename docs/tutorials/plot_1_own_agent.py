r"""
Your own agent from (A, B, C)
=============================

This tutorial takes a model of your own — here a continuous-time oscillator, sampled — through
the whole workflow: check the assumptions, design a protocol from the model alone, build a
network, simulate, read the verdict and the figure.
"""

# %%
# The model
# ---------
# A harmonic oscillator :math:`\ddot q = -\omega_0^2 q + u`, measured in position, sampled with
# a zero-order hold at :math:`\Delta t = 0.2`. Sampling an undamped oscillator puts its
# eigenvalues on the unit circle, which Assumption 1 allows (closed unit disc).
import numpy as np
from scipy.signal import cont2discrete

import delaysync as ds

w0, dt = 1.0, 0.2
Ac = np.array([[0.0, 1.0], [-(w0**2), 0.0]])
Bc = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])
A, B, *_ = cont2discrete((Ac, Bc, C, np.zeros((1, 1))), dt, method="zoh")

agent = ds.Agent(A, B, C, name="oscillator")
print(
    "eigenvalues of A:",
    np.linalg.eigvals(agent.A).round(4),
    "moduli",
    np.abs(np.linalg.eigvals(agent.A)).round(12),
)

# %%
# Design: from the model alone
# ----------------------------
# :func:`delaysync.design` takes the agent and nothing else — there is no argument for a graph,
# a number of agents or a delay. Because :math:`C \ne I` it picks Protocol 2 (partial-state
# coupling); the gains come from the Riccati equation with :math:`Q = I, R = I`.
protocol = ds.design(agent)
print(protocol.kind, "| K =", protocol.K.round(4), "| H^T =", protocol.H.T.round(4))
print(
    "certificate (graph-free part):",
    {k: round(v, 4) for k, v in protocol.certificate().items()},
)

# %%
# The protocol in the generic form :math:`(A_c, B_1, B_2, B_z, F_c, H_c)` of the paper's problem
# statement is what the simulator runs and what you would deploy: four controller states here
# (:math:`\hat x_i` and :math:`\chi_i`).
ctrl = protocol.controller
print({name: getattr(ctrl, name).shape for name in ("Ac", "B1", "B2", "Bz", "Fc", "Hc")})

# %%
# Other ways to get gains: your own (checked for Schur stability) or by pole placement.
own = ds.design(agent, K=protocol.K, H=protocol.H)
placed = ds.design(agent, method="place", poles_K=[0.3, 0.4], poles_H=[0.1, 0.2])
print(own.method, placed.method, np.linalg.eigvals(A - B @ placed.K).round(6))

# %%
# A gain that is not stabilizing is refused with the spectral radius found:
try:
    ds.design(agent, K=[[0.0, 0.0]], H=protocol.H)
except ds.DesignError as err:
    print("DesignError:", err)

# %%
# Assumption 1 is checked. An agent with a mode outside the unit disc cannot be synchronized
# scale-free (the design would need to know a bound on the weights):
try:
    ds.design(ds.Agent(1.05 * A, B, C))
except ds.ModelError as err:
    print("ModelError:", err)

# %%
# Full-state coupling
# -------------------
# With :math:`C = I` the same call returns Protocol 1 (only :math:`\chi_i`, no observer).
full = ds.design(ds.Agent(A, B, np.eye(2)))
print(full.kind, "controller states:", full.controller.nc)

# %%
# A network, then a simulation
# ----------------------------
# Fifty agents on a random tree with output delays :math:`\kappa` and protocol delays
# :math:`\hat\kappa` drawn in 1–5 per link, and :math:`\kappa_{1r} = 3`. The exosystem of
# identical agents uses the agents' own :math:`A` and :math:`C`.
tree = ds.random_tree(50, delay=[1, 5], protocol_delay=[1, 5], root_delay=3, seed=4)
exo = ds.Exosystem.for_agent(agent, x0=[1.0, 0.0])
print(tree.summary())

res = ds.simulate(tree, protocol, exo, steps=400, record=[1, 2, 10, 25, 50], seed=0)
print(res.message)
print("settling step", res.settling_step, "| transient peak", round(res.transient_peak, 3))

# %%
# The figure: each state component of the recorded agents with the reference (dashed), the
# errors :math:`\|e_i(k)\| = \|x_i(k) - x_r(k - \kappa_{ir})\|` on a log scale, and the tree (too
# large to draw with its delays here, so it is summarised).
fig = ds.plot_result(res, tree, title="50 sampled oscillators, Protocol 2")

# %%
# The summary that ``delaysync run --json`` prints is available as a dict:
summary = res.summary()
print(
    {
        k: summary[k]
        for k in (
            "agents",
            "steps",
            "protocol",
            "synchronized",
            "settling_step",
            "max_error_final",
        )
    }
)

# %%
# The same scenario as a file
# ---------------------------
# Everything above fits a scenario file, which the command line runs
# (``delaysync run oscillators.toml --plot osc.png``)::
#
#     name = "oscillators"
#     [exosystem]
#     x0 = [1.0, 0.0]
#     [agent]
#     A = [[0.980067, 0.198669], [-0.198669, 0.980067]]
#     B = [[0.019933], [0.198669]]
#     C = [[1.0, 0.0]]
#     [network]
#     generator = "random"
#     agents = 50
#     delay = [1, 5]
#     protocol_delay = [1, 5]
#     root_delay = 3
#     seed = 4
#     [simulation]
#     steps = 400
