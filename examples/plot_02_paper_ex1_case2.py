r"""
paper-ex1-case2: five identical agents, the same protocol
=========================================================

Example 1, case II: five agents on the tree 1 → 2, 1 → 3, 3 → 4, 3 → 5 with
:math:`\kappa_{1r} = 2`, :math:`\kappa_{21} = 2`, :math:`\kappa_{31} = 4`, :math:`\kappa_{43} = 1`,
:math:`\kappa_{53} = 2`, :math:`\hat\kappa_{31} = 5`, :math:`\hat\kappa_{43} = 2`,
:math:`\hat\kappa_{53} = 2` (the omitted :math:`\hat\kappa_{21}` is the same link's
:math:`\kappa_{21}`). **The protocol is the one of case I**, unchanged: that is what scale-free
means.

The figure shows each state component of every agent with the reference
(dashed), the errors :math:`\|e_i(k)\|` on a log scale, and the tree with both delays
(:math:`\kappa`, :math:`\hat\kappa`) on every edge. The same run from the command line::

    delaysync run paper-ex1-case2 --plot paper-ex1-case2.png
"""

# %%
# Load the built-in scenario and design its protocol. The design sees the agent model(s)
# only; the tree and its delays are used by the simulation alone.
import delaysync as ds

sc = ds.load_scenario("paper-ex1-case2")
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
fig = ds.plot_result(res, sc.tree, title=f"paper-ex1-case2: {res.message}")
