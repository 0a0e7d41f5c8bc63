r"""
Design from python-control, simulate there, compare
====================================================

A control researcher's agent is often a python-control :class:`~control.StateSpace` already:
:meth:`delaysync.Agent.from_statespace` takes it in, and a designed protocol leaves delaysync
the same way — :meth:`delaysync.HomogeneousProtocol.to_statespace` returns a python-control
system with named inputs ``zeta_bar[i]``, ``zeta_hat[i]``, ``z[i]`` (:math:`\bar\zeta_i,
\hat\zeta_i, z_i`) and outputs ``u[i]``, ``xi[i]`` (:math:`u_i, \xi_i`), and
:meth:`delaysync.Agent.to_statespace` one with input ``u[i]`` and outputs ``y[i]``, ``z[i]``, so
that :func:`control.interconnect` wires them by name. This tutorial checks the design with
python-control's own tools — independently of delaysync's simulator: the poles of one agent's
loop against the theory, a time response against delaysync's simulation, and the amplification
of one hop against delaysync's number. Needs the extra ``control``
(``pip install "delaysync[control]"``).
"""

# %%
# In: a python-control model, designed by delaysync
# --------------------------------------------------
import control
import matplotlib.pyplot as plt
import numpy as np

import delaysync as ds

s = np.sqrt(3) / 2
A = np.array([[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]])
B = np.array([[1.0], [1.0], [0.0]])
C = np.array([[1.0, 0, 1.0]])
sys = control.ss(A, B, C, 0, True)  # dt=True: discrete time, unit sampling period

agent = ds.Agent.from_statespace(sys)
protocol = ds.design(agent)  # Protocol 2 from the model alone (K, H from the DARE)
print(protocol)  # its short repr: kind, sizes, gains and the design certificate

# %%
# Out: the protocol and the agent as python-control systems, signals named
K, H = protocol.K, protocol.H
ctrl = protocol.to_statespace()
plant = agent.to_statespace()
n, m, p, nc = agent.n, agent.m, agent.p, protocol.controller.nc
print("protocol:", ctrl.input_labels, "->", ctrl.output_labels)
print("agent:   ", plant.input_labels, "->", plant.output_labels)


def names(prefix, k):
    return [f"{prefix}[{i}]" for i in range(k)]


def interface(c):
    """What the network delivers to the root: ζ̄ = c (y − r), ζ̂ = c ξ (the exosystem shares ξ = 0)."""
    D = np.block(
        [
            [c * np.eye(p), np.zeros((p, n)), -c * np.eye(p)],
            [np.zeros((n, p)), c * np.eye(n), np.zeros((n, p))],
        ]
    )
    return control.ss(
        [],
        [],
        [],
        D,
        True,
        inputs=names("y", p) + names("xi", n) + names("r", p),
        outputs=names("zeta_bar", p) + names("zeta_hat", n),
        name="network",
    )


# %%
# The root's loop: poles against the theory
# -----------------------------------------
# The root has :math:`c_1 = 1/2`. Its closed loop (agent + controller + the network interface)
# should have exactly the eigenvalues of :math:`A - BK`, :math:`\bar d_{11} A = \tfrac12 A` and
# :math:`A - HC` (:ref:`cascade-proof`), computed here with numpy alone.
root = control.interconnect(
    [plant, ctrl, interface(0.5)], inplist=names("r", p), outlist=names("y", p) + names("u", m)
)
poles = np.sort_complex(root.poles())
theory = np.sort_complex(
    np.concatenate(
        [np.linalg.eigvals(A - B @ K), np.linalg.eigvals(0.5 * A), np.linalg.eigvals(A - H @ C)]
    )
)
print("max |pole - theory| =", np.max(np.abs(poles - theory)))
print("largest |pole| =", np.abs(poles).max().round(6), "= max(ρ(A−BK), ρ(A)/2, ρ(A−HC))")

# %%
# A time response against delaysync's simulator
# ---------------------------------------------
# One agent, exosystem delay :math:`\kappa_{1r} = 3`: python-control's
# :func:`~control.forced_response` with input :math:`r(k) = y_r(k - 3)` (zero before it has
# arrived) must reproduce ``ds.simulate`` on a one-agent tree, state for state.
T, kappa = 80, 3
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])
x0 = np.array([1.0, -0.5, 0.2])
tree1 = ds.Tree.from_edges([], root=1, root_delay=kappa, nodes=[1])
res = ds.simulate(tree1, protocol, exo, steps=T, initial={1: x0}, record="all")

k = np.arange(T + 1)
xr = np.array([np.linalg.matrix_power(A, j) @ exo.x0 for j in range(T + 1)])
r = np.zeros((p, T + 1))
r[:, kappa:] = (xr[: T + 1 - kappa] @ C.T).T
resp = control.forced_response(
    root, T=k, U=r, X0=np.concatenate([x0, np.zeros(nc)]), return_x=True
)
x_control = resp.states[:n].T
print(
    "max |x(python-control) - x(delaysync)| =", np.abs(x_control - res.states[:, 0, :n]).max()
)

fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
for i in range(n):
    ax.plot(k, x_control[:, i], lw=2, alpha=0.5, label=f"$x_{i + 1}$ (python-control)")
    ax.plot(k, res.states[:, 0, i], "k:", lw=1)
ax.plot(k[kappa:], xr[: T + 1 - kappa, 0], "r--", lw=1, label=r"$x_{r,1}(k-\kappa_{1r})$")
ax.set(xlabel="k", title="one agent: python-control (colour) and delaysync (dotted) agree")
ax.legend(fontsize=8, ncol=2)

# %%
# One hop of the cascade: the H∞ norm
# -----------------------------------
# A child with unit link weight (:math:`c = 1/3`) is driven by its parent's output and shared
# variable. In deviation from the synchronized motion the map from the parent's
# :math:`(y_j, \xi_j)` to the child's :math:`(y_i, \xi_i)` is one hop of the cascade
# (:ref:`theory-transients`); the delays are unitary on the unit circle and do not change its
# H∞ norm, so they are left out here. python-control computes the norm from the state-space
# model; delaysync's ``hop_amplification`` from a frequency grid.
c = 1 / 3
D = np.block(
    [
        [c * np.eye(p), np.zeros((p, n)), -c * np.eye(p), np.zeros((p, n))],
        [np.zeros((n, p)), c * np.eye(n), np.zeros((n, p)), -c * np.eye(n)],
    ]
)
child_net = control.ss(
    [],
    [],
    [],
    D,
    True,
    inputs=names("y", p) + names("xi", n) + names("yp", p) + names("xip", n),
    outputs=names("zeta_bar", p) + names("zeta_hat", n),
    name="network",
)
hop = control.interconnect(
    [plant, ctrl, child_net],
    inplist=names("yp", p) + names("xip", n),
    outlist=names("y", p) + names("xi", n),
)
hinf_control = control.norm(hop, p="inf")
hinf_delaysync = ds.hop_amplification(protocol, weights=[1.0]).hinf
print(f"one hop, H∞: python-control {hinf_control:.6g}, delaysync {hinf_delaysync:.6g}")

# %%
# The exported controller in the paper's notation, ready to be implemented on an agent:
# :math:`x_c(k+1) = A_c x_c + B_1\bar\zeta + B_2\hat\zeta + B_z z`, :math:`u = F_c x_c`,
# :math:`\xi = H_c x_c` — the same matrices as ``protocol.controller``.
g = protocol.controller
print(
    np.allclose(ctrl.A, g.Ac),
    np.allclose(ctrl.B, np.hstack([g.B1, g.B2, g.Bz])),
    np.allclose(ctrl.C, np.vstack([g.Fc, g.Hc])),
)
