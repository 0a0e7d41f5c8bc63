r"""
Sweeps on joblib and on a Dask cluster, resumed after a kill
============================================================

"Any tree, any :math:`N`, any delays" is a claim to test many times. A **sweep** designs one
protocol from the models — before any trial — and then runs random trials: a random tree
(generator, :math:`N`, branching), random delays :math:`\kappa, \hat\kappa, \kappa_{1r}`, random
weights and initial states. Every trial has its own seed from
:class:`numpy.random.SeedSequence`, so any trial can be re-run alone; the results table is
rewritten atomically after every batch, so a killed sweep loses nothing and resumes where it
stopped.

The built-in sweeps (``delaysync sweep sweep-homogeneous``: 10 000 trials, :math:`N` up to
10 000, delays up to 100) take minutes; this page runs a small one.
"""

# %%
# A sweep file
# ------------
# It names a base scenario (models, exosystem, protocol, tolerance) and ranges to draw from.
# ``delaysync show sweep-homogeneous`` prints the built-in one with every key.
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import delaysync as ds
from delaysync.plotting import sweep_figure
from delaysync.sweep import rerun_trial, summarize

work = Path(tempfile.mkdtemp(prefix="delaysync-sweep-"))
sweep_file = work / "small-sweep.toml"
sweep_file.write_text(
    """
name = "small-sweep"
base = "paper-ex1-case3"      # Example 1 agent, the paper's K and H
trials = 120
seed = 7
batch = 6                     # trials per work unit and per atomic rewrite of the table

[ranges]
generator = ["random", "kary", "star", "path"]
agents = [3, 400]
log_uniform = true
branching = [2, 4]
delay = [1, 20]
protocol_delay = [1, 20]
root_delay = [0, 50]
weight = [0.5, 2.0]
initial_scale = [0.1, 10.0]

[ranges.path]
agents = [3, 12]
""",
    encoding="utf-8",
)


def rows_in(table):
    if not table.exists():
        return 0
    with open(table, newline="", encoding="utf-8") as fh:
        return sum(1 for _ in csv.DictReader(fh))


# %%
# Run it from the command line on joblib, and kill it
# ---------------------------------------------------
# ``--jobs 2`` runs batches on two local processes (extra ``parallel``). We start the sweep,
# wait until a few batches are in the table, and kill the whole process group with SIGKILL —
# no chance to clean up, as after a crash or a pre-empted cluster job.
table = work / "small-sweep.csv"
cmd = [
    sys.executable,
    "-m",
    "delaysync",
    "sweep",
    str(sweep_file),
    "--out",
    str(table),
    "--jobs",
    "2",
    "--quiet",
]
proc = subprocess.Popen(
    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
)
deadline = time.monotonic() + 120
while rows_in(table) < 12 and proc.poll() is None and time.monotonic() < deadline:
    time.sleep(0.05)
if proc.poll() is None:
    os.killpg(proc.pid, signal.SIGKILL)
proc.wait()
print(
    f"killed with return code {proc.returncode}; "
    f"the table holds {rows_in(table)} complete trials of 120"
)

# %%
# Resume: ``--resume`` checks that the table belongs to the same sweep (a fingerprint in
# ``small-sweep.csv.meta.json``) and runs only the missing trials.
done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, check=False)
print(done.stdout)
print("exit code", done.returncode, "| rows now:", rows_in(table))

# %%
# The same in Python, on a local Dask cluster
# -------------------------------------------
# :func:`delaysync.run_sweep` takes ``scheduler=ADDRESS`` (the CLI's ``--scheduler``) to send the batches
# to a Dask distributed cluster (extra ``dask``). A local cluster with two in-process workers
# stands in for a real one here; for a remote cluster pass its ``tcp://host:8786`` address. (A
# local cluster of worker *processes* works too, inside the usual
# ``if __name__ == "__main__":`` guard that multiprocessing needs.)
from distributed import LocalCluster  # noqa: E402

sw = ds.load_sweep(sweep_file)
protocol = sw.scenario.design()  # once, from the model alone
with LocalCluster(
    n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0"
) as cluster:
    print("cluster at", cluster.scheduler_address)
    rows = ds.run_sweep(
        sw, work / "dask.csv", scheduler=cluster.scheduler_address, protocol=protocol
    )

# %%
# The Dask rows are the joblib rows: the same seeds give the same trees, delays and states, so
# the two tables agree in every column but ``seconds``.


def table_rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return {
            r["trial"]: {k: v for k, v in r.items() if k != "seconds"}
            for r in csv.DictReader(fh)
        }


print(
    "joblib table == Dask table (all columns but 'seconds'):",
    table_rows(table) == table_rows(work / "dask.csv"),
)

# %%
# Reading the summary
# -------------------
# ``hop_amplification`` is the per-hop gain of the designed protocol (:ref:`theory-transients`)
# over the weights' range; ``observed_growth_per_hop`` is the growth of the largest transient
# peak with depth that the trials showed.
amp = ds.hop_amplification(protocol, [0.5, 1.0, 2.0])
summary = summarize(sw, rows, amp)
for key in (
    "trials",
    "synchronized",
    "pass_rate",
    "max_agents",
    "max_depth",
    "max_path_delay",
    "worst_error_over_bound",
    "observed_growth_per_hop",
):
    print(f"{key:24s} {getattr(summary, key)}")
print(
    "predicted growth rate per hop:",
    round(amp.growth_rate, 3),
    "| H∞ norm:",
    round(amp.hinf, 3),
)

# %%
# The sweep's figure: settling step against depth × max delay, final error against
# :math:`N`, transient peak against depth with the fitted and the predicted growth.
# ``ds.plot_sweep(rows, "small-sweep.png", amp)`` writes it to a file (the CLI's ``--plot``);
# :func:`delaysync.plotting.sweep_figure` returns the figure itself.
title = f"small-sweep: {summary.synchronized}/{summary.trials} synchronized"
ds.plot_sweep(rows, work / "small-sweep.png", amp, title=title)
fig = sweep_figure(rows, amp, title=title)

# %%
# Re-run one trial alone
# ----------------------
# ``delaysync sweep small-sweep.toml --rerun 17 --write-scenario trial17.toml`` repeats trial 17
# and saves it as an ordinary scenario, which ``delaysync run trial17.toml`` reproduces number
# for number:
row, text = rerun_trial(sw, 17, protocol)
(work / "trial17.toml").write_text(text, encoding="utf-8")
res = ds.load_scenario(work / "trial17.toml").simulate()
print(
    f"trial 17: {row.generator} tree, N = {row.N}, final error {row.final_error:.3e}; "
    f"as a scenario: {res.max_error_final:.3e}"
)
