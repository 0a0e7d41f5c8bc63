import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
os.environ.setdefault("CI", "1")

from delaysync import examples

# the paper's Example 1 (delaysync.examples is the one copy of the paper's numbers)
EX1_A, EX1_B, EX1_C, EX1_K, EX1_H = (
    examples.matrix(M) for M in (examples.EX1_A, examples.EX1_B, examples.EX1_C, examples.EX1_K, examples.EX1_H)
)


@pytest.fixture
def ex1_agent():
    from delaysync import Agent

    return Agent(EX1_A, EX1_B, EX1_C)


@pytest.fixture
def ex1_protocol(ex1_agent):
    from delaysync import design

    return design(ex1_agent, K=EX1_K, H=EX1_H)


def random_assumption1_agent(rng, full_state=False):
    """A random (A, B, C) satisfying Assumption 1 with modes on the unit circle, at −1 and a
    Jordan block at 1, mixed by a random similarity."""
    from delaysync import Agent

    blocks = []
    kinds = rng.permutation(["rot", "minus1", "jordan", "stable"])[: rng.integers(1, 4)]
    for kd in kinds:
        if kd == "rot":
            th = rng.uniform(0.1, np.pi - 0.1)
            blocks.append(np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
        elif kd == "minus1":
            blocks.append(np.array([[-1.0]]))
        elif kd == "jordan":
            blocks.append(np.array([[1.0, 1.0], [0.0, 1.0]]))
        else:
            blocks.append(np.array([[rng.uniform(-0.9, 0.9)]]))
    n = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    o = 0
    for b in blocks:
        J[o : o + b.shape[0], o : o + b.shape[0]] = b
        o += b.shape[0]
    T = rng.standard_normal((n, n)) + 2 * np.eye(n)
    A = T @ J @ np.linalg.inv(T)
    m = int(rng.integers(1, 3))
    B = rng.standard_normal((n, m))
    C = np.eye(n) if full_state else rng.standard_normal((int(rng.integers(1, 3)), n))
    return Agent(A, B, C)
