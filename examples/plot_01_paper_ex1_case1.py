r"""
paper-ex1-case1: three identical agents, Protocol 2
===================================================

The paper's Example 1, case I: three identical agents (A, B, C) with
:math:`x_r(0) = (0.3, 0.1, 0.1)`, the paper's gains :math:`K = (0.0695, 1.7625, 1.2051)` and
:math:`H = (1.4327, 0.4143, 0.6993)^{\mathsf T}`, on the tree 1 → 2, 1 → 3 with
:math:`\kappa_{21} = 3`, :math:`\kappa_{31} = 2`, :math:`\hat\kappa_{21} = 2`. The paper omits
:math:`\kappa_{1r}` and :math:`\hat\kappa_{31}`; the built-in scenario sets them to 2 (the value of
:math:`\kappa_{1r}` in cases II and III, and the same link's :math:`\kappa_{31}`).

The figure shows each state component of every agent with the reference
(dashed), the errors :math:`\|e_i(k)\|` on a log scale, and the tree with both delays
(:math:`\kappa`, :math:`\hat\kappa`) on every edge. The same run from the command line::

    delaysync run paper-ex1-case1 --plot paper-ex1-case1.png
"""

# %%
# Load the built-in scenario and design its protocol. The design sees the agent model(s)
# only; the tree and its delays are used by the simulation alone.
import delaysync as ds

sc = ds.load_scenario("paper-ex1-case1")
protocol = sc.design()
print(sc.description)
print("K =", protocol.K.round(4).tolist())
print("H =", protocol.H.round(4).tolist())

# %%
# The network: path delays :math:`\kappa_{ir}` and the certificate of ``delaysync check``
# (:func:`delaysync.certify`; ``rho_network`` is the spectral radius of the whole delayed
# error cascade, :ref:`theory-certificate`).
print(dict(zip(sc.tree.labels, sc.tree.path_delays.tolist())))
cert = ds.certify(sc.tree, protocol, sc.models_arg())
for name in ("rho_A_minus_BK", "rho_A_minus_HC", "max_dbar_ii_times_rho_A", "rho_network"):
    print(f"{name:24s} {getattr(cert, name):<8.4g} (< 1 required)")
print("conditions met:", cert.conditions_met)

# %%
# Simulate, recording every agent, and draw the figure.
res = sc.simulate(protocol, record="all")
print(res.message)
fig = ds.plot_result(res, sc.tree, title=f"paper-ex1-case1: {res.message}")
