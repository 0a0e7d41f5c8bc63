r"""
A networkx graph with delay attributes
======================================

Networks usually come as graphs. :meth:`delaysync.Tree.from_networkx` reads a
:class:`networkx.DiGraph` whose edges point parent → child and whose edge attributes carry the
weight :math:`a_{ij}`, the output delay :math:`\kappa_{ij}` and the protocol delay
:math:`\hat\kappa_{ij}`. Node labels can be anything hashable; reports and figures use them.
"""

# %%
# A tree with named agents
# ------------------------
import networkx as nx
import numpy as np

import delaysync as ds

G = nx.DiGraph()
G.add_edge("leader", "north", delay=2, protocol_delay=2)
G.add_edge("leader", "south", delay=5, protocol_delay=1, weight=0.5)
G.add_edge("north", "north-east", delay=1, protocol_delay=4)
G.add_edge("north", "north-west", delay=3)  # protocol_delay defaults to the same link's delay
G.add_edge("south", "south-east", delay=2, protocol_delay=2, weight=2.0)
G.graph["root_delay"] = 2  # κ_1r: exosystem → leader

tree = ds.Tree.from_networkx(G)
print("root:", tree.root, "| depth:", tree.depth)
print("path delays κ_ir:", dict(zip(tree.labels, tree.path_delays.tolist())))
print("coupling coefficients c_i:", dict(zip(tree.labels, tree.coefficients.round(3).tolist())))

# %%
# Attribute names are arguments, so a graph that calls them differently needs no renaming:
H = nx.relabel_nodes(G, str.upper)
for _, _, d in H.edges(data=True):
    d["lag"] = d.pop("delay")
tree_H = ds.Tree.from_networkx(H, delay="lag", root_delay=2)
print(tree_H.edges()[:2])

# %%
# Simulate the paper's Example 1 agents on it
# -------------------------------------------
s = np.sqrt(3) / 2
agent = ds.Agent([[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]], [[1], [1], [0]], [[1, 0, 1]])
protocol = ds.design(agent, K=[[0.0695, 1.7625, 1.2051]], H=[[1.4327], [0.4143], [0.6993]])
exo = ds.Exosystem.for_agent(agent, x0=[0.3, 0.1, 0.1])
res = ds.simulate(tree, protocol, exo, steps=150, record="all", seed=1)
print(res.message)
fig = ds.plot_result(res, tree, title="a networkx tree with named agents")

# %%
# What is not a directed spanning tree is refused
# -----------------------------------------------
# The theory needs one path from the exosystem to every agent (:ref:`theory-delays`). A node
# with two parents, a cycle or an unreachable node is an error that names the node(s):
G2 = G.copy()
G2.add_edge("south", "north-west", delay=1)  # a second parent
try:
    ds.Tree.from_networkx(G2)
except ds.NetworkError as err:
    print("NetworkError:", err)

G3 = G.copy()
G3.add_edges_from([("relay-1", "relay-2"), ("relay-2", "relay-1")])  # a cycle off the tree
try:
    ds.Tree.from_networkx(G3)
except ds.NetworkError as err:
    print("NetworkError:", err)

G4 = G.copy()
G4.add_node("lonely")  # no link at all: a second root
try:
    ds.Tree.from_networkx(G4, root="leader")
except ds.NetworkError as err:
    print("NetworkError:", err)

# %%
# From a general communication graph to a tree
# --------------------------------------------
# A real communication graph usually has more links than a tree. Choose a spanning tree that
# suits you — here the arborescence that minimises the total output delay, so that every agent
# is as close in time to the exosystem as the graph allows — and keep only its links.
rng = np.random.default_rng(0)
mesh = nx.gnp_random_graph(30, 0.15, seed=3, directed=True)
mesh.add_edges_from((0, j) for j in range(1, 30) if not nx.has_path(mesh, 0, j))
for *_, d in mesh.edges(data=True):
    d["delay"] = int(rng.integers(1, 8))
    d["protocol_delay"] = int(rng.integers(1, 8))
mesh.remove_edges_from(
    [(u, 0) for u in list(mesh.predecessors(0))]
)  # node 0 hears the exosystem
arb = nx.minimum_spanning_arborescence(mesh, attr="delay", preserve_attrs=True)
tree_mesh = ds.Tree.from_networkx(arb, root=0, root_delay=1)
print(
    f"{mesh.number_of_edges()} links in the graph, {len(tree_mesh.edges())} in the tree;",
    "max path delay",
    tree_mesh.path_delays.max(),
)
res = ds.simulate(tree_mesh, protocol, exo, steps=300, seed=2)
print(res.message)

# %%
# And back: :meth:`delaysync.Tree.to_networkx` returns a DiGraph with the same attributes,
# for drawing with networkx or analysing with its algorithms.
back = tree.to_networkx()
print(back.graph, list(back.edges(data=True))[:1])
