"""An independent, plain per-agent simulation of Protocols 1 and 2 (for tests only).

Written straight from the paper's protocol equations and SPEC §2, with Python dictionaries of
per-agent histories, no ring buffers, no generic form, no vectorisation.
"""

import numpy as np


def reference_simulation(edges, root, root_delay, A, B, C, K, H, xr0, x0, steps, history="zero"):
    """edges: {child: (parent, weight, kappa, kappa_hat)}; returns {label: [x(0..T)]} and x_r."""
    labels = [root] + list(edges)
    n = A.shape[0]
    full = H is None
    xr = [np.asarray(xr0, float)]
    for _ in range(steps):
        xr.append(A @ xr[-1])
    x = {i: [np.asarray(x0[i], float)] for i in labels}
    xh = {i: [np.zeros(n)] for i in labels}
    chi = {i: [np.zeros(n)] for i in labels}

    def y_of(j, k):
        if k < 0:
            k = 0 if history == "initial" else None
        if k is None:
            return np.zeros(C.shape[0])
        return C @ (xr[k] if j == "exo" else x[j][k])

    def chi_of(j, k):
        if j == "exo":
            return np.zeros(n)
        if k < 0:
            return np.zeros(n) if history == "zero" else chi[j][0]
        return chi[j][k]

    for k in range(steps):
        for i in labels:
            if i == root:
                par, c, kap, kaph = "exo", 0.5, root_delay, 0
            else:
                par, w, kap, kaph = edges[i]
                c = w / (2 + w)
            zbar = c * (C @ x[i][k] - y_of(par, k - kap))
            zhat = c * (chi[i][k] - chi_of(par, k - kaph))
            u = -K @ chi[i][k]
            if full:
                chi_next = A @ chi[i][k] + B @ u + A @ zbar - A @ zhat
            else:
                xh_next = A @ xh[i][k] - B @ K @ zhat + H @ (zbar - C @ xh[i][k])
                chi_next = A @ chi[i][k] + B @ u + A @ xh[i][k] - A @ zhat
                xh[i].append(xh_next)
            chi[i].append(chi_next)
            x[i].append(A @ x[i][k] + B @ u)
    return x, xr
