r"""
String stability: transient peak and error floor against depth
==============================================================

The paper's design converges on every tree, but a tree is a cascade and its hop gain is 12.9
(:ref:`theory-string-stability`): the transient grows with depth when :math:`\kappa \ne \hat\kappa`,
and one step of time-varying delay (``jitter_pattern = [0, 1]``) gives an error floor that
grows about twice per hop. Here four designs run on paths of depth 5 to 40 (κ drawn in 1–10):

* **paper** — Protocol 2 with the paper's K and H, κ̂ drawn independently of κ;
* **aligned** — the same design on aligned channels, emulated on ideal links by
  κ̂ := κ := max(κ, κ̂) (what ``[links] align = true`` does);
* **classic** — the built-in ``compare-classic`` protocol (low-gain K, no ζ̂ channel);
* **tuned** — the design of ``delaysync tune paper-ex1-case1 --max-rho 0.95``: the same
  observer-based structure with K and H optimised for the least hop gain under the
  all-networks certificate (its gains are copied below, so this page builds in seconds).

Left: the transient peak :math:`\max_{i,k}\|e_i(k)\|` on ideal links. Right: the error floor
(max over the last quarter) with κ̂ = κ and ``jitter_pattern = [0, 1]``, with
``predicted_error_floor`` dashed.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np

import delaysync as ds
from delaysync.examples import EX1_H, EX1_K, example1_agent
from delaysync.tuning import observer_protocol

agent = example1_agent()
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])
paper = ds.design(agent, K=EX1_K, H=EX1_H)
classic = ds.load_scenario("compare-classic").design()
# the gains of `delaysync tune paper-ex1-case1 --max-rho 0.95` (its "chosen" K and H)
K_TUNED = [[0.023415147860650833, 1.619167373863111, 1.4026278768562155]]
H_TUNED = [[0.28213506340432487], [0.031146509930504416], [0.7909527061735414]]
tuned = observer_protocol(agent, K_TUNED, H_TUNED)
designs = {"paper": paper, "classic": classic, "tuned": tuned}
for name, p in designs.items():
    s = ds.string_stability(p, 1 / 3, 1 / 3)
    loops = ds.certify(ds.path_tree(3), p).rho_network
    print(
        f"{name:8s} hop gain {s.hop_gain:.7f}  aligned {s.hop_gain_aligned:.4f}  growth/hop {s.growth_per_hop:.4f}"
        f"  string-stable {s.string_stable}  rho_network (unit weights) {loops:.3f}"
    )


# %%
# Paths of depth d with κ in [1, 10]; κ̂ independent, equal, or aligned (both := max).
def path(depth, rule, seed=1):
    rng = np.random.default_rng(seed)
    k, kh = rng.integers(1, 11, depth), rng.integers(1, 11, depth)
    if rule == "equal":
        kh = k
    elif rule == "aligned":
        k = kh = np.maximum(k, kh)
    return ds.Tree.from_edges(
        [(i + 1, i + 2, 1.0, int(k[i]), int(kh[i])) for i in range(depth)], root_delay=2
    )


depths = [5, 10, 20, 40]
steps = 3000
peaks = {
    "paper": [ds.simulate(path(d, "indep"), paper, exo, steps).transient_peak for d in depths],
    "aligned": [
        ds.simulate(path(d, "aligned"), paper, exo, steps).transient_peak for d in depths
    ],
    "classic": [
        ds.simulate(path(d, "indep"), classic, exo, steps).transient_peak for d in depths
    ],
    "tuned": [ds.simulate(path(d, "indep"), tuned, exo, steps).transient_peak for d in depths],
}
jitter = {"jitter_pattern": [0, 1]}
floors, predicted = {}, {}
for name, p in (("paper", paper), ("aligned", paper), ("classic", classic), ("tuned", tuned)):
    runs = [
        ds.simulate(
            path(d, "aligned" if name == "aligned" else "equal"), p, exo, steps, links=jitter
        )
        for d in depths
    ]
    floors[name] = [r.error_floor for r in runs]
    predicted[name] = [r.extra["predicted_error_floor"] for r in runs]
for name in peaks:
    print(f"{name:8s} peak {np.round(peaks[name], 3)}  floor {np.array(floors[name])}")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
colors = {"paper": "C3", "aligned": "C1", "classic": "C0", "tuned": "C2"}
for name in peaks:
    axes[0].plot(depths, peaks[name], "o-", color=colors[name], label=name)
    axes[1].plot(depths, floors[name], "o-", color=colors[name], label=name)
    axes[1].plot(depths, predicted[name], "--", color=colors[name], lw=1)
axes[0].set_title("transient peak, ideal links")
axes[1].set_title("error floor, κ̂ = κ, jitter_pattern [0, 1] (dashed: predicted)")
for ax in axes:
    ax.set_yscale("log")
    ax.set_xlabel("depth of the path")
    ax.grid(True, which="both", alpha=0.3)
    ax.axhline(0.4866, color="0.5", ls=":", lw=1)
axes[0].set_ylabel("max_{i,k} ||e_i(k)||  (dotted: reference amplitude)")
axes[1].legend()
fig.tight_layout()
plt.show()

# %%
# The aligned paper design keeps its transient small (its aligned hop gain is 1) but not its
# floor: a time-varying common delay still breaks the ζ̂ cancellation on every hop. The tuned
# design has no ζ̂ channel to break and a hop gain of 1 within 1e-6: its floor stays at the
# size of the reference's own lag mismatch at every depth.
