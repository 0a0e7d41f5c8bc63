r"""
paper-ex2-case3: ten heterogeneous agents, depth four
=====================================================

Example 2, case III: ten heterogeneous agents on the tree and with the delays of Example 1,
case III. Each output :math:`y_i` follows :math:`y_r(k - \kappa_{ir})`.

The figure shows each output component of every agent with the reference
(dashed), the errors :math:`\|e_i(k)\|` on a log scale, and the tree with both delays
(:math:`\kappa`, :math:`\hat\kappa`) on every edge. The same run from the command line::

    delaysync run paper-ex2-case3 --plot paper-ex2-case3.png
"""

# %%
# Load the built-in scenario and design its protocol. The design sees the agent model(s)
# and the exosystem only; the tree and its delays are used by the simulation alone.
import delaysync as ds

sc = ds.load_scenario("paper-ex2-case3")
protocol = sc.design()
print(sc.description)
print("K =", protocol.K.round(4).tolist())
print("H =", protocol.H.round(4).tolist())
print("target: n_q =", protocol.target.n_q, ", A =", protocol.target.A.tolist())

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
fig = ds.plot_result(res, sc.tree, title=f"paper-ex2-case3: {res.message}")
