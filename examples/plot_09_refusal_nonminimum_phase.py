r"""
Refusal of a non-minimum-phase agent
====================================

Protocol 3 needs every agent model to be minimum phase — all invariant zeros strictly inside
the unit disc. The paper leaves this implicit; it is necessary (:ref:`minimum-phase`): a zero
:math:`z_0` with :math:`|z_0| \ge 1` is a mode of the compensated agent that its output cannot
see and no pre-compensator can move. delaysync refuses such a model in Step 2, before anything
is simulated, with a message naming the model and the zero.

The agent :math:`x_1^+ = x_2`, :math:`x_2^+ = u`, :math:`y = -b\,x_1 + x_2` has the transfer
function :math:`(z - b)/z^2`, so its invariant zero is :math:`b`.
"""

# %%
import delaysync as ds

exo = ds.Exosystem(
    [[0, 1, 0], [0, 0, 1], [1, -1, 1]], [[1, 0, 0]], x0=[0.3, 0.1, 0.1]
)  # Example 2's


def agent_with_zero(b):
    return ds.Agent([[0, 1], [0, 0]], [[0], [1]], [[-b, 1]], name=f"zero-at-{b}")


# %%
# A zero at 2: refused, with the reason.
try:
    ds.design_heterogeneous([agent_with_zero(2.0)], exo)
except ds.DesignError as err:
    print(f"{type(err).__name__}: {err}")

# %%
# The same in a network with other, harmless models: the whole design is refused, because one
# model cannot be compensated. The command line reports it in one line and exits with code 2.
example2_triple_integrator = ds.Agent(
    [[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0], [0], [1]], [[1, 0, 0]], name="type-b"
)
try:
    ds.design_heterogeneous([example2_triple_integrator, agent_with_zero(-1.0)], exo)
except ds.DesignError as err:
    print(f"{type(err).__name__}: {err}")

# %%
# A zero at 0.5 is inside the unit disc: the design goes through, and the pre-compensator
# records the zero it had to keep as a hidden (decaying) mode.
protocol = ds.design_heterogeneous([example2_triple_integrator, agent_with_zero(0.5)], exo)
for pre, model in zip(protocol.precompensators, protocol.models):
    print(
        model.name,
        "infinite-zero orders",
        pre.orders,
        "invariant zeros",
        pre.zeros.round(6).tolist(),
    )
for check in protocol.check_models():
    print(
        f"{check.model}: max |G_compensated - G_target| = {check.tf_deviation:.1e}, "
        f"hidden modes rho = {check.hidden_spectral_radius:.3g}"
    )
