"""The navigator's per-tick arithmetic as compiled kernels: the attitude extrapolation and the
EKF prediction, which every control tick and every measurement run.

Written as numpy they are a dozen calls on 3x3 and 6x6 arrays each (about 40 us in a warm
loop, 150-200 us in a real-time tick that finds the interpreter's caches cold); compiled, each
is one call of a few microseconds. Plain loops, no BLAS (numba's ``@`` needs SciPy's BLAS,
which the onboard set does not carry) and no fastmath, so the results are the same on every
run and machine. ``cache=True``: compiled once per machine, then loaded.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def rotate_by_rate(R: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """``R @ exp([omega dt]x)`` (Rodrigues): the attitude ``dt`` s later at body rates ``omega``."""
    px, py, pz = omega[0] * dt, omega[1] * dt, omega[2] * dt
    a = math.sqrt(px * px + py * py + pz * pz)
    K = np.array([[0.0, -pz, py], [pz, 0.0, -px], [-py, px, 0.0]])
    E = np.eye(3)
    if a < 1e-9:
        E += K
    else:
        s, c = math.sin(a) / a, (1.0 - math.cos(a)) / (a * a)
        for i in range(3):
            for j in range(3):
                kk = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
                E[i, j] += s * K[i, j] + c * kk
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = R[i, 0] * E[0, j] + R[i, 1] * E[1, j] + R[i, 2] * E[2, j]
    return out


@njit(cache=True, nogil=True)
def predict(x: np.ndarray, P: np.ndarray, R: np.ndarray, dt: float, noise: np.ndarray):
    """(x, P) ``dt`` s later for the state [north, east, down, u, v, w]: position integrates the
    body velocity rotated by ``R`` (body -> NED), velocity is a random walk driven by white
    acceleration of spectral densities ``noise`` (per body axis)::

        F = [[I, R dt], [0, I]],  G = [[dt^2/2 R], [dt I]],  Q = G diag(noise) G^T / dt
        x' = F x,  P' = F P F^T + Q  (symmetrised)
    """
    F = np.eye(6)
    G = np.zeros((6, 3))
    for i in range(3):
        G[3 + i, i] = dt
        for j in range(3):
            F[i, 3 + j] = R[i, j] * dt
            G[i, j] = 0.5 * dt * dt * R[i, j]
    x1 = x.copy()
    for i in range(3):
        x1[i] += (R[i, 0] * x[3] + R[i, 1] * x[4] + R[i, 2] * x[5]) * dt
    FP = np.zeros((6, 6))
    for i in range(6):
        for k in range(6):
            f = F[i, k]
            if f != 0.0:
                for j in range(6):
                    FP[i, j] += f * P[k, j]
    P1 = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += FP[i, k] * F[j, k]
            q = 0.0
            for k in range(3):
                q += G[i, k] * noise[k] * G[j, k]
            P1[i, j] = acc + q / dt
    for i in range(6):
        for j in range(i + 1, 6):
            m = 0.5 * (P1[i, j] + P1[j, i])
            P1[i, j] = m
            P1[j, i] = m
    return x1, P1
