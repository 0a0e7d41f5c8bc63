"""The verdict campaign of issue 17: how often each claim of ``delaysync run`` holds on random cases.

Usage (from the repository root; ~1 000 cases take a few CPU minutes)::

    PYTHONPATH=src:tests python benchmarks/verdict_campaign.py --examples 1000 --out campaign.json

Cases come from ``tests/verdict_cases.py`` (random trees up to 7 agents with κ̂ up to 90,
Protocols 1–3, generic protocols with F_c scaled by 0.5–2 and with a barely excited extra mode of
modulus 0.97–1.08; horizons T in 10..250; both history rules). For each case:

* ``T`` run (with the look-ahead) against a ``4T`` run (without): the property
  "synchronized at T ⇒ synchronized at 4T, same settling step, errors ≤ bound on [T, 4T]";
  false ``not_settled``: not_settled at T although the 4T run settled at or before T;
* the hint: an undecided T run's ``steps_needed`` R, run at R — decided?
* ``steps = "auto"``: decided? (within its cap);
* the estimates: observed transient peak (max over the 4T and auto runs) against
  ``predicted_transient_peak``, observed settling step against ``predicted_settling_step``.

Prints one JSON object (and writes it with ``--out``). ``--rows FILE`` appends each case's row as it is done
(hypothesis is derandomized, so a cut-off campaign is a prefix of the full one) and ``--summarize FILE`` prints
the summary of such a file.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections import Counter

import numpy as np
from hypothesis import HealthCheck, given, settings
from verdict_cases import cases, run

from delaysync.analysis.cascade import rho_network
from delaysync.closedloop import make_groups
from delaysync.io.scenario import load_scenario

ROWS: list[dict] = []
HINT_KEYS = ("kind", "T", "rho", "status", "hint", "hint_status")


def one(case: dict) -> dict:
    T = case["T"]
    rho = rho_network(case["tree"], make_groups(case["tree"], case["protocol"], case["agents"])).rho_network
    short = run(case, T)
    long = run(case, 4 * T, look_ahead=False)
    # steps="auto" and the hint's run as a user runs them: engine="auto", so a continuation past the crossover
    # moves to the compiled engine (on numpy a 10⁶-step continuation ran past the campaign's patience)
    auto = _with_alarm(lambda: run(case, "auto", engine="auto"), AUTO_SECONDS)
    row = {"kind": case["kind"], "T": T, "rho": rho, "status": short.verdict.status}
    if auto is None:  # a run this campaign could not wait for (past AUTO_SECONDS)
        row.update(auto="timeout", auto_steps=None, auto_decided=None, auto_cap=None)
    else:
        row["auto"], row["auto_steps"], row["auto_decided"] = auto.verdict.status, auto.steps, auto.verdict.decided
        row["auto_cap"] = auto.extra["steps_auto"]["cap"]
    if short.synchronized:
        tail = long.max_error[T:]
        row["property_ok"] = bool(
            long.synchronized and long.settling_step == short.settling_step and np.all(tail <= short.bound)
        )
    row["false_not_settled"] = bool(
        short.verdict.status == "not_settled" and long.synchronized and long.settling_step <= T
    )
    row["false_horizon_short"] = bool(
        short.verdict.status == "horizon_short" and long.synchronized and long.settling_step <= T
    )
    if not short.verdict.decided:
        R = short.verdict.steps_needed
        at_R = _with_alarm(lambda: run(case, R, engine="auto"), AUTO_SECONDS)
        if at_R is None:  # R steps past the campaign's patience: counted apart
            row["hint"], row["hint_decided"], row["hint_status"] = R, None, "timeout"
        else:
            row["hint"], row["hint_decided"], row["hint_status"] = R, at_R.verdict.decided, at_R.verdict.status
        if auto is not None and auto.synchronized:
            row["hint_over_needed"] = R / auto.verdict.steps_needed
    if auto is None:
        return row
    p = auto.prediction
    observed = max(np.nan_to_num(long.transient_peak), np.nan_to_num(auto.transient_peak))
    if p is not None and rho < 1:
        row["peak"], row["peak_estimate"] = float(observed), float(p.transient_bound)
        if auto.synchronized:
            row["settle"], row["settle_estimate"] = auto.settling_step, p.settling_step
    return row


#: the campaign's patience with one ``steps = "auto"`` run or one run at the hint R; such runs are counted apart
#: (``auto_timeouts``, ``hint_timeouts``), not waited for (0 of each in the 1 000-case run of stop 23)
AUTO_SECONDS = 120


class _Timeout(BaseException):
    pass


def _with_alarm(fn, seconds: int):
    """fn(), or None when it runs past ``seconds`` (SIGALRM)."""

    def _raise(signum, frame):
        raise _Timeout

    old = signal.signal(signal.SIGALRM, _raise)
    signal.alarm(seconds)
    try:
        return fn()
    except _Timeout:
        return None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _quantiles(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {}
    q = np.quantile(x, [0.0, 0.01, 0.1, 0.5, 0.9, 0.99, 1.0])
    return dict(zip(["min", "p1", "p10", "median", "p90", "p99", "max"], map(float, q)))


def summarize(rows: list[dict]) -> dict:
    n = len(rows)
    syn = [r for r in rows if "property_ok" in r]
    hint = [r for r in rows if r.get("hint_decided") is not None]
    est = [r for r in rows if "peak_estimate" in r]
    settle = [r for r in rows if "settle_estimate" in r]
    ratio = [r["peak"] / r["peak_estimate"] for r in est if r["peak_estimate"] > 0]
    return {
        "cases": n,
        "kinds": dict(Counter(r["kind"] for r in rows)),
        "statuses_at_T": dict(Counter(r["status"] for r in rows)),
        "unstable_cases": sum(r["rho"] >= 1 for r in rows),
        "synchronized_at_T": len(syn),
        "property_violations": sum(not r["property_ok"] for r in syn),
        "false_not_settled": sum(r["false_not_settled"] for r in rows),
        "false_not_settled_rate": sum(r["false_not_settled"] for r in rows) / max(n, 1),
        "false_horizon_short": sum(r["false_horizon_short"] for r in rows),
        "undecided_at_T": sum("hint_decided" in r for r in rows),
        "hint_timeouts": sum("hint_decided" in r and r["hint_decided"] is None for r in rows),
        "hint_decides": sum(r["hint_decided"] for r in hint),
        "hint_decides_rate": sum(r["hint_decided"] for r in hint) / max(len(hint), 1),
        "hint_failures": [{k: r[k] for k in HINT_KEYS} for r in hint if not r["hint_decided"]][:20],
        "hint_over_needed": _quantiles([r["hint_over_needed"] for r in hint if "hint_over_needed" in r]),
        "auto_timeouts": sum(r["auto_decided"] is None for r in rows),
        "auto_decides": sum(bool(r["auto_decided"]) for r in rows),
        "auto_decides_rate": sum(bool(r["auto_decided"]) for r in rows)
        / max(sum(r["auto_decided"] is not None for r in rows), 1),
        "auto_steps_over_cap": _quantiles([r["auto_steps"] / r["auto_cap"] for r in rows if r["auto_cap"]]),
        "transient_estimate_cases": len(est),
        "transient_estimate_exceeded": sum(r["peak"] > r["peak_estimate"] for r in est),
        "observed_over_estimate": _quantiles(ratio),
        "settling_observed_minus_estimate": _quantiles([r["settle"] - r["settle_estimate"] for r in settle]),
    }


def paper() -> dict:
    """Observed transient peak and settling step against the estimates on the six paper scenarios."""
    out = {}
    for e in (1, 2):
        for c in (1, 2, 3):
            name = f"paper-ex{e}-case{c}"
            res = load_scenario(name).simulate()
            p = res.prediction
            out[name] = {
                "observed_peak": res.transient_peak,
                "estimate": p.transient_bound,
                "estimate_over_observed": p.transient_bound / res.transient_peak,
                "observed_settling": res.settling_step,
                "estimated_settling": p.settling_step,
            }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=1000)
    ap.add_argument("--out")
    ap.add_argument(
        "--rows",
        help="append each case's row to this JSON-lines file as it is done (a cut-off campaign keeps what it did)",
    )
    ap.add_argument("--summarize", metavar="ROWS", help="only summarize a --rows file (no new cases)")
    args = ap.parse_args(argv)
    if args.summarize:
        with open(args.summarize) as f:
            ROWS.extend(json.loads(line) for line in f if line.strip())
        sys.stdout.write(json.dumps({"summary": summarize(ROWS)}, indent=1, default=float) + "\n")
        return 0

    quiet = list(HealthCheck)

    @settings(max_examples=args.examples, deadline=None, suppress_health_check=quiet, derandomize=True, database=None)
    @given(case=cases())
    def campaign(case):
        ROWS.append(one(case))
        if args.rows:
            with open(args.rows, "a") as f:
                f.write(json.dumps(ROWS[-1], default=float) + "\n")

    campaign()
    result = {"summary": summarize(ROWS), "paper": paper()}
    text = json.dumps(result, indent=1, default=float)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
            json.dump(ROWS, open(args.out + ".rows.json", "w"), default=float)
    sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
