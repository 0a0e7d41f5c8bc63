"""Exceptions raised by delaysync.

Every error caused by bad input derives from :class:`DelaysyncError`, itself a
``ValueError``, and carries a one-line message that names the offending field,
matrix or node, so the CLI can print it without a traceback (exit code 2). A broken internal invariant (a bug
in delaysync, not in the input) raises :class:`InternalError` instead: exit code 3.
"""

from __future__ import annotations

__all__ = [
    "DelaysyncError",
    "ModelError",
    "NetworkError",
    "DesignError",
    "ScenarioError",
    "MemoryEstimateError",
    "InternalError",
]


class DelaysyncError(ValueError):
    """Base class for bad input (exit code 2 in the CLI).

    Examples
    --------
    >>> import delaysync as ds
    >>> try:
    ...     ds.load_scenario("no-such-scenario")
    ... except ds.DelaysyncError as exc:
    ...     print(type(exc).__name__, isinstance(exc, ValueError))
    ScenarioError True
    """


class ModelError(DelaysyncError):
    """An agent or exosystem model is malformed or violates an assumption.

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.Agent([[1, 2]], [[1]], [[1]])
    Traceback (most recent call last):
        ...
    delaysync.errors.ModelError: matrix agent.A must be square; got shape (1, 2)
    """


class NetworkError(DelaysyncError):
    """The communication network is not a valid directed spanning tree.

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.Tree.from_edges([(1, 2), (2, 1)])
    Traceback (most recent call last):
        ...
    delaysync.errors.NetworkError: network: cycle through node 1; no node is without a parent (no root)
    """


class DesignError(DelaysyncError):
    """A protocol cannot be designed, or user-given gains are not acceptable."""


class ScenarioError(DelaysyncError):
    """A scenario file is malformed (unknown key, wrong type, ...).

    Examples
    --------
    >>> import delaysync as ds
    >>> ds.load_scenario("no-such-scenario")
    Traceback (most recent call last):
        ...
    delaysync.errors.ScenarioError: scenario: 'no-such-scenario' is neither a file nor a built-in scenario (...)
    """


class MemoryEstimateError(DelaysyncError):
    """A run would need more memory than the machine has available."""


class InternalError(RuntimeError):
    """An internal invariant failed: a bug in delaysync, not bad input (exit code 3 in the CLI)."""
