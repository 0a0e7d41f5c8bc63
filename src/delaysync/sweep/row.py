"""One row of a sweep's results table: the typed :class:`TrialRow` and its CSV form."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

__all__ = ["COLUMNS", "TrialRow"]


@dataclass(frozen=True)
class TrialRow:
    """The result of one trial: its draws, its tree, its horizon and its errors.

    ``final_error`` is max_i ‖e_i(T)‖ at the final horizon T, ``bound`` the tolerance bound it is
    compared with, ``transient_peak`` max over k and i of ‖e_i(k)‖; ``settling_step`` is None when
    the bound was never met; ``information_horizon`` is H (the horizon rule starts from it) and
    ``verdict`` the run's :attr:`delaysync.analysis.Verdict.status`. Mapping-style access
    (``row["N"]``) is kept for code written against
    the dict rows of delaysync 0.1.

    Attributes
    ----------
    trial, seed, state_seed : int
        The trial, the seed of its draws and of its initial states (from
        :class:`numpy.random.SeedSequence`, so any trial can be re-run alone).
    generator : str
        The tree generator drawn (``random``, ``kary``, ``star``, ``path``).
    N, depth : int
        Number of agents and depth of the tree.
    branching : int or None
        k of a ``kary`` tree.
    root_delay, max_path_delay, max_delay, max_protocol_delay : int
        κ_1r, max_i κ_ir, and the largest κ and κ̂ over the links.
    information_horizon : int
        H, the step after which every agent has heard the exosystem.
    min_weight, max_weight : float
        Range of the drawn weights a_ij.
    initial_scale : float
        Scale of the initial states.
    horizon, extensions : int
        Final horizon T and how often it was extended.
    final_error, bound, transient_peak : float
        max_i ‖e_i(T)‖, the bound it is compared with, and max_k,i ‖e_i(k)‖.
    settling_step : int or None
        First step from which the error stays within the bound.
    synchronized, roundoff_limited : bool
        The verdict, and whether the error stopped at the round-off floor.
    verdict : str
        The verdict's status.
    seconds : float
        Time of the trial.
    """

    trial: int
    seed: int
    state_seed: int
    generator: str
    N: int
    depth: int
    branching: int | None
    root_delay: int
    max_path_delay: int
    information_horizon: int
    max_delay: int
    max_protocol_delay: int
    min_weight: float
    max_weight: float
    initial_scale: float
    horizon: int
    extensions: int
    final_error: float
    bound: float
    transient_peak: float
    settling_step: int | None
    synchronized: bool
    verdict: str
    roundoff_limited: bool
    seconds: float
    #: sweeps with ``loss``/``jitter`` ranges: the trial's links and its steady-state error floor
    loss: float | None = None
    jitter: int | None = None
    error_floor: float | None = None

    def __getitem__(self, key: str):
        return getattr(self, key)

    def to_dict(self) -> dict:
        """The row as JSON keys (``sweep --rerun --json``), in column order (no link keys for ideal links)."""
        d = asdict(self)
        if self.loss is None:
            for k in LINK_COLUMNS:
                d.pop(k)
        return d

    def to_csv(self) -> dict[str, str]:
        """The row as the table's strings: ``""`` for None, ``true``/``false``, ``repr`` of floats."""
        return {c: _fmt(_KIND[c], getattr(self, c)) for c in COLUMNS}

    @classmethod
    def from_csv(cls, row: dict[str, str]) -> TrialRow:
        """A row read back from the table.

        Parameters
        ----------
        row : dict of str to str
            One row of :class:`csv.DictReader` on the table.

        Returns
        -------
        TrialRow

        Raises
        ------
        ValueError
            When a cell is malformed.
        """
        return cls(**{c: _parse(_KIND[c], row[c]) for c in COLUMNS if c in row or c not in LINK_COLUMNS})


def _kind(annotation: str) -> str:
    return next(k for k in ("bool", "float", "int", "str") if k in annotation)


#: Columns of the results table, in order.
COLUMNS = tuple(f.name for f in fields(TrialRow))
#: columns a table written before non-ideal links lacks (read back as None)
LINK_COLUMNS = ("loss", "jitter", "error_floor")
_KIND = {f.name: _kind(str(f.type)) for f in fields(TrialRow)}


def _fmt(kind: str, v) -> str:
    if v is None:
        return ""
    if kind == "bool":
        return "true" if v else "false"
    if kind == "float":
        return repr(float(v))
    return str(v)


def _parse(kind: str, s: str):
    if s == "":
        return None
    if kind == "bool":
        if s not in ("true", "false"):
            raise ValueError(f"not a boolean: {s!r}")
        return s == "true"
    if kind == "int":
        return int(s)
    if kind == "float":
        return float(s)
    return s
