r"""
Heterogeneous MIMO agents, and how to read a refusal
====================================================

Protocol 3 (:ref:`theory-heterogeneous`) synchronizes the *outputs* of non-identical
introspective agents to an exosystem of their own. This tutorial designs it for agents with two
outputs — different state dimensions, a non-square agent, an agent that measures only part of
its state — simulates them on a random tree, and then walks through the refusals: what each
message says and what to change.
"""

# %%
# The exosystem: two outputs
# --------------------------
# A sampled oscillator in the first output and a constant (set-point) in the second:
# :math:`(C_r, A_r)` observable, eigenvalues on the unit circle (Assumption 3).
import numpy as np

import delaysync as ds

th = 0.15
Ar = np.array([[np.cos(th), np.sin(th), 0], [-np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
Cr = np.array([[1.0, 0, 0], [0, 0, 1.0]])
exo = ds.Exosystem(Ar, Cr, x0=[1.0, 0.0, 0.5])

# %%
# Three agent models
# ------------------
# * ``carts``: two sampled double integrators (4 states, 2 inputs); it measures only its
#   positions, :math:`C^m = C` — enough, since :math:`(C^m, A)` is detectable;
# * ``actuated``: an unstable 3-state agent with **three** inputs for two outputs (non-square,
#   :math:`m > p`) and full measurement;
# * ``chain``: a two-input agent whose outputs see the inputs after 1 and after 2 steps
#   (infinite-zero orders 1 and 2).
dbl = np.array([[1.0, 1.0], [0.0, 1.0]])
Z2 = np.zeros((2, 2))
carts_C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
carts = ds.Agent(
    np.block([[dbl, Z2], [Z2, dbl]]),
    np.kron(np.eye(2), [[0.0], [1.0]]),
    carts_C,
    Cm=carts_C,
    name="carts",
)
actuated = ds.Agent(
    [[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.0, 0.0, 1.0]],
    np.eye(3),
    [[1.0, 0, 0], [0, 1.0, 0]],
    name="actuated",
)
chain = ds.Agent(
    [[0.5, 0, 0], [0, 0, 1.0], [0, 0, 0.2]],
    [[1.0, 0], [0, 0], [0, 1.0]],
    [[1.0, 0, 0], [0, 1.0, 0]],
    name="chain",
)
models = [carts, actuated, chain]

# %%
# Design: Steps 1–4
# -----------------
# The design takes the distinct models and the exosystem — nothing about the network. Step 1
# chooses the uniform rank :math:`n_q` from the models' largest infinite-zero order and the
# exosystem's observability indices.
protocol = ds.design_heterogeneous(models, exo)
tgt = protocol.target
print(
    f"target model: n_q = {tgt.n_q}, {tgt.A.shape[0]} states, "
    f"observability indices {tgt.observability_indices}"
)
print("eigenvalues of the target A:", np.round(np.linalg.eigvals(tgt.A), 4))
for model, pre in zip(protocol.models, protocol.precompensators):
    print(
        f"{model.name:9s} infinite-zero orders {pre.orders}, "
        f"invariant zeros {np.round(pre.zeros, 4).tolist()}, "
        f"pre-compensator states {pre.A_h.shape[0]}"
    )

# %%
# ``check_models()`` checks Step 2's claim for every model: the compensated agent's transfer matrix
# from :math:`v` to :math:`y` equals the target's, and the modes it hides are Schur.
for check in protocol.check_models():
    print(
        f"{check.model:9s} max |G_compensated - G_target| = {check.tf_deviation:.1e}, "
        f"hidden modes rho = {check.hidden_spectral_radius:.3g}"
    )

# %%
# Simulate on a random tree
# -------------------------
# 60 agents, the three models dealt in turn; ``models=(models, model_index)`` tells the
# simulator which model each agent (in the tree's internal order) has.
tree = ds.random_tree(60, delay=[1, 6], protocol_delay=[1, 6], root_delay=2, seed=5)
model_index = np.arange(tree.n_agents) % len(models)
res = ds.simulate(
    tree,
    protocol,
    exo,
    steps=500,
    models=(models, model_index),
    record=[1, 2, 3, 30, 60],
    seed=0,
)
print(res.message)
fig = ds.plot_result(res, tree, title="three MIMO agent types, Protocol 3")

# %%
# Reading a refusal
# -----------------
# Every refusal is a :class:`delaysync.DelaysyncError` (a ``ValueError``) with one line that
# names the model (``Agent.name``), the requirement that failed and what was found. From the
# command line the same line goes to stderr and the exit code is 2. The requirements are
# checked in the order of the design, so the first message is about the first obstacle.


def refusal(models, exo, **kw):
    try:
        ds.design_heterogeneous(models, exo, **kw)
    except ds.DelaysyncError as err:
        print(f"{type(err).__name__}: {err}")


# %%
# **Wrong number of outputs** (requirement R1): every agent must have :math:`p` outputs, like
# the exosystem.
refusal([ds.Agent(dbl, [[0.0], [1.0]], [[1.0, 0.0]], name="single-output")], exo)

# %%
# **Not right-invertible** (Assumption 2, item 2): two outputs driven by one input cannot be
# steered independently.
refusal([ds.Agent(np.eye(2) * 0.5, [[1.0], [1.0]], np.eye(2), name="one-input")], exo)

# %%
# **Not minimum phase** (R4, the requirement the paper leaves implicit,
# :ref:`minimum-phase`): an invariant zero on or outside the unit circle.
refusal(
    [
        ds.Agent(
            [[0, 1.0, 0], [0, 0, 0], [0, 0, 0.5]],
            [[0, 0], [1.0, 0], [0, 1.0]],
            [[-1.5, 1.0, 0], [0, 0, 1.0]],
            name="zero-at-1.5",
        )
    ],
    exo,
)

# %%
# **n_q too small** (R3): asking for a smaller uniform rank than a model's infinite-zero order
# (here ``chain`` has order 2) or the exosystem's observability index.
refusal(models, exo, n_q=1)

# %%
# **Local measurement not detectable** (Assumption 2, item 3): this cart measures only its
# velocities, so the positions — modes at 1 — are invisible to its observer.
blind = ds.Agent(
    carts.A, carts.B, carts.C, Cm=[[0, 1.0, 0, 0], [0, 0, 0, 1.0]], name="blind-carts"
)
refusal([blind], exo)

# %%
# **Exosystem** (Assumption 3): not observable, or a mode outside the unit disc.
refusal(
    models,
    ds.Exosystem(Ar, [[1.0, 0, 0], [0, 1.0, 0]], x0=[1.0, 0, 0.5], name="exo-unobservable"),
)
refusal(models, ds.Exosystem(1.02 * Ar, Cr, x0=[1.0, 0, 0.5], name="exo-growing"))
