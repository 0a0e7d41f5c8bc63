"""The paper's numerical examples, as data: matrices, gains, targets and initial conditions.

Example 1 (homogeneous MAS, Protocol 2): the agent (A, B, C) of eq. (1) with the gains K
and H printed in the paper. Example 2 (heterogeneous introspective MAS, Protocol 3): four agent
models (types a–d) of eq. (37), the exosystem (A_r, C_r), the target model of Step 1 and
the gains K and H printed in the paper. Matrices are nested tuples (immutable); the functions
build fresh models from them.
"""

from __future__ import annotations

import numpy as np

from .models import Agent, Exosystem

__all__ = [
    "EX1_A",
    "EX1_B",
    "EX1_C",
    "EX1_K",
    "EX1_H",
    "XR0",
    "example1_agent",
    "example1_exosystem",
    "EX2_MODELS",
    "EX2_LABELS",
    "EX2_AR",
    "EX2_CR",
    "EX2_TARGET",
    "EX2_K",
    "EX2_H",
    "example2_models",
    "example2_exosystem",
    "matrix",
]

_S3 = np.sqrt(3) / 2

#: Example 1: the agent's A, B and C
EX1_A = ((0.5, 1.0, 1.0), (0.0, _S3, -0.5), (0.0, 0.5, _S3))
EX1_B = ((1.0,), (1.0,), (0.0,))
EX1_C = ((1.0, 0.0, 1.0),)
#: Example 1: the paper's gains (A − BK and A − HC Schur)
EX1_K = ((0.0695, 1.7625, 1.2051),)
EX1_H = ((1.4327,), (0.4143,), (0.6993,))
#: initial state x_r(0) of the exosystem in both examples
XR0 = (0.3, 0.1, 0.1)

#: Example 2: the agent models (A_i, B_i, C_i), C_i^m = I
EX2_MODELS = {
    "type-a": (
        ((0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0, 2.0, 1.0, 1.0), (1.0, 1.0, 1.0, 0.0)),
        ((0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0)),
        ((0.0, 0.0, 1.0, 0.0),),
    ),
    "type-b": (((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)), ((0.0,), (0.0,), (1.0,)), ((1.0, 0.0, 0.0),)),
    "type-c": (
        (
            (0.0, 0.0, 0.0, 1.0, 0.0),
            (0.0, 1.0, -1.0, 0.0, 1.0),
            (0.0, 1.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 1.0, 0.0, 0.0),
            (1.0, 1.0, 0.0, 0.0, 1.0),
        ),
        ((0.0, 0.0), (1.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 1.0)),
        ((0.0, 0.0, 1.0, 0.0, 0.0),),
    ),
    "type-d": (((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (-2.0, 1.0, 0.0)), ((0.0,), (0.0,), (1.0,)), ((1.0, 0.0, 0.0),)),
}
#: Example 2 with 10 agents: which agents have which model
EX2_LABELS = {"type-a": (1, 6), "type-b": (2, 7), "type-c": (3, 4, 8, 9), "type-d": (5, 10)}
#: Example 2: the exosystem (A_r, C_r)
EX2_AR = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (1.0, -1.0, 1.0))
EX2_CR = ((1.0, 0.0, 0.0),)
#: Example 2: the target model (Ǎ_r, B̌_r, Č_r) of Step 1 given in the paper
EX2_TARGET = {"A": EX2_AR, "B": ((0.0,), (0.0,), (1.0,)), "C": EX2_CR}
#: Example 2: the paper's gains on the target model
EX2_K = ((1.006, -0.99, 0.6),)
EX2_H = ((0.9,), (-0.35,), (-0.225,))


def example1_agent() -> Agent:
    """Example 1's agent (A, B, C)."""
    return Agent(EX1_A, EX1_B, EX1_C)


def example1_exosystem(x0=XR0) -> Exosystem:
    """Example 1's exosystem: the agent's own A and C (eq. (5)), x_r(0) = ``x0``."""
    return Exosystem(EX1_A, EX1_C, x0)


def example2_models(names=("type-a", "type-b", "type-c", "type-d")) -> list[Agent]:
    """Example 2's agent models, named by type, in the order asked for."""
    return [Agent(*EX2_MODELS[nm], name=nm) for nm in names]


def example2_exosystem(x0=XR0) -> Exosystem:
    """Example 2's exosystem (A_r, C_r), x_r(0) = ``x0``."""
    return Exosystem(EX2_AR, EX2_CR, x0)


def matrix(value) -> np.ndarray:
    """A float array from one of this module's nested tuples."""
    return np.array(value, dtype=float)
