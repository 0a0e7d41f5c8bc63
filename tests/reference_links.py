"""An independent per-agent loop of Protocol 2 on non-ideal links (for tests only).

Written from the semantics in the docstring of :mod:`delaysync.simulation.links`, not from the
engines: per-agent Python lists of the whole history, and for every receiver and step a scan of
*every* sample sent so far for the newest one that has arrived (s + κ + δ(s) ≤ k, not lost). The
only thing taken from the library is the documented draw function ``link_draws`` (checked on its
own against the formula in tests/test_links.py).

``packets = "joint"``: one packet per send step carries y and ξ, so the protocol channel takes the
output channel's draw (δ and lost of channel 0). ``align = true``: a receiver below the root uses
y_j(s) and ξ_j(s) of one send step s, the newest s whose two samples have both arrived (each over
its own nominal delay, κ and κ̂) and neither was lost; the root's y_r is not paired (ξ_r = 0).
"""

import numpy as np

from delaysync.simulation.links import link_draws


def received(history, k, kappa, draws, default):
    """The value a receiver uses at step k: the newest arrived sample, else ``default``."""
    best = None
    for s in range(k + 1):
        delta, lost = draws(s)
        if not lost and s + kappa + delta <= k:
            best = s  # s increases: the last hit is the newest sample
    return default if best is None else history[best]


def received_pair(ysrc, xsrc, k, kappa, kappa_hat, draws_y, draws_x, dy, dx):
    """Aligned channels: (y_j(s), ξ_j(s)) of the newest send step s whose two samples have arrived."""
    best = None
    for s in range(k + 1):
        (d0, lost0), (d1, lost1) = draws_y(s), draws_x(s)
        if not lost0 and not lost1 and s + kappa + d0 <= k and s + kappa_hat + d1 <= k:
            best = s
    return (dy, dx) if best is None else (ysrc[best], xsrc[best])


def reference_links(tree, links, A, B, C, K, H, xr0, x0, steps, history="zero"):
    """Protocol 2 (x̂, χ) over ``tree`` (a delaysync Tree) on ``links``; returns x[i][k] (internal order) and x_r."""
    N, n = tree.n_agents, A.shape[0]
    xr = [np.asarray(xr0, float)]
    for _ in range(steps):
        xr.append(A @ xr[-1])
    yr = [C @ v for v in xr]
    x = [[np.asarray(x0[i], float)] for i in range(N)]
    xh = [[np.zeros(n)] for _ in range(N)]
    chi = [[np.zeros(n)] for _ in range(N)]
    y = [[C @ x[i][0]] for i in range(N)]
    cache = {}

    joint = getattr(links, "packets", "independent") == "joint"
    align = bool(getattr(links, "align", False))

    def draws(i, ch):
        ch = 0 if joint else ch  # one packet: one draw for both channels

        def f(s):
            if (i, ch, s) not in cache:
                cache[(i, ch, s)] = link_draws(links, i, ch, s)
            return cache[(i, ch, s)]

        return f

    for k in range(steps):
        for i in range(N):
            j = int(tree.parent[i])
            c = 0.5 if j < 0 else tree.weight[i] / (2 + tree.weight[i])
            ysrc = yr if j < 0 else y[j]
            xsrc = [np.zeros(n)] * (k + 1) if j < 0 else chi[j]
            dy = ysrc[0] if history == "initial" else np.zeros(C.shape[0])
            dx = xsrc[0] if history == "initial" else np.zeros(n)
            kap, kaph = int(tree.delay[i]), int(tree.protocol_delay[i])
            if align and j >= 0:
                y_par, chi_par = received_pair(ysrc, xsrc, k, kap, kaph, draws(i, 0), draws(i, 1), dy, dx)
            else:
                y_par = received(ysrc, k, kap, draws(i, 0), dy)
                chi_par = received(xsrc, k, kaph, draws(i, 1), dx)
            zbar = c * (y[i][k] - y_par)
            zhat = c * (chi[i][k] - chi_par)
            u = -K @ chi[i][k]
            xh[i].append(A @ xh[i][k] - B @ K @ zhat + H @ (zbar - C @ xh[i][k]))
            chi[i].append(A @ chi[i][k] + B @ u + A @ xh[i][k] - A @ zhat)
            x[i].append(A @ x[i][k] + B @ u)
        for i in range(N):  # outputs of step k+1, once every agent has moved (parents may come after)
            y[i].append(C @ x[i][k + 1])
    return x, xr
