"""Direct collocation schemes for ``dx/dt = f(x)`` on ``N`` mesh intervals of length ``h``.

A scheme places the trajectory's points on the normalised time ``tau`` in [0, 1], says at
which points the dynamics are imposed (``dyn``: those carry an acceleration and a control),
writes the collocation defects as vectorised CasADi expressions of the matrices ``X`` (one
column per point) and ``F`` (one column per dynamics point), and integrates a quantity given
at the dynamics points (``weights``, summing to 1 over the horizon).

- ``trapezoidal``: ``N + 1`` points; ``x1 - x0 = h/2 (f0 + f1)``; controls piecewise linear.
  Second order.
- ``hermite_simpson`` (separated form): ``2N + 1`` points (mesh points and midpoints);
  ``xm = (x0 + x1)/2 + h/8 (f0 - f1)`` and ``x1 - x0 = h/6 (f0 + 4 fm + f1)``; controls
  piecewise quadratic. Fourth order in the states.
- ``radau``: Radau IIA collocation of degree ``d`` (default 3): ``N d + 1`` points; the state is
  a polynomial of degree ``d`` on each interval through its start and the ``d`` Radau points
  (the last one is the interval's end); ``dx/dt`` is imposed at the Radau points. Order
  ``2d - 1``, L-stable (suits the stiff contact). The dynamics are not imposed at ``tau = 0``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

METHODS = ("trapezoidal", "hermite_simpson", "radau")


class Scheme:
    """One of :data:`METHODS` on ``intervals`` mesh intervals (module docstring)."""

    def __init__(self, method: str, intervals: int, degree: int = 3):
        if method not in METHODS:
            raise ValueError(f"unknown collocation method {method!r}; known: {', '.join(METHODS)}")
        if intervals < 1:
            raise ValueError("intervals must be at least 1")
        self.method, self.N, self.degree = method, int(intervals), int(degree)
        N = self.N
        if method == "trapezoidal":
            self.tau = np.linspace(0.0, 1.0, N + 1)
            self.dyn = np.arange(N + 1)
            w = np.full(N + 1, 1.0 / N)
            w[0] = w[-1] = 0.5 / N
            self.per = 1
        elif method == "hermite_simpson":
            self.tau = np.linspace(0.0, 1.0, 2 * N + 1)
            self.dyn = np.arange(2 * N + 1)
            w = np.zeros(2 * N + 1)
            w[0::2] = 2.0 / (6.0 * N)
            w[0] = w[-1] = 1.0 / (6.0 * N)
            w[1::2] = 4.0 / (6.0 * N)
            self.per = 2
        else:
            d = self.degree
            c = np.array([0.0] + list(ca.collocation_points(d, "radau")))
            self.c = c
            # C[r, j]: derivative at c_j of the Lagrange polynomial of c_r; B[j]: its integral
            C = np.zeros((d + 1, d + 1))
            B = np.zeros(d + 1)
            for r in range(d + 1):
                poly = np.poly1d([1.0])
                for s in range(d + 1):
                    if s != r:
                        poly *= np.poly1d([1.0, -c[s]]) / (c[r] - c[s])
                dp = np.polyder(poly)
                for j in range(d + 1):
                    C[r, j] = dp(c[j])
                B[r] = np.polyint(poly)(1.0)
            self.C, self.B = C, B
            self.tau = np.concatenate([[0.0]] + [(k + c[1:]) / N for k in range(N)])
            self.dyn = np.arange(1, N * d + 1)
            w = np.zeros(N * d + 1)
            for k in range(N):
                w[k * d + 1: k * d + d + 1] = B[1:] / N
            self.per = d
        self.weights_all = w
        """quadrature weights at all points (sum 1)"""
        self.weights = w[self.dyn]
        """quadrature weights at the dynamics points (sum 1)"""
        self.points = len(self.tau)
        self.ndyn = len(self.dyn)
        self.mesh = np.arange(0, self.points, self.per)
        """indices of the mesh points (interval boundaries)"""

    def defects(self, X, F, h):
        """collocation defects, one column per condition; ``X`` (n, points), ``F`` (n, ndyn)"""
        N = self.N
        # explicit, positive slice bounds: CasADi's DM reads a negative stop with a step wrongly
        P = self.points
        if self.method == "trapezoidal":
            return X[:, 1:P] - X[:, 0:P - 1] - (h / 2) * (F[:, 1:P] + F[:, 0:P - 1])
        if self.method == "hermite_simpson":
            x0, xm, x1 = X[:, 0:P - 1:2], X[:, 1:P:2], X[:, 2:P:2]
            f0, fm, f1 = F[:, 0:P - 1:2], F[:, 1:P:2], F[:, 2:P:2]
            d1 = xm - (x0 + x1) / 2 - (h / 8) * (f0 - f1)
            d2 = x1 - x0 - (h / 6) * (f0 + 4 * fm + f1)
            return ca.horzcat(d1, d2)
        d = self.degree
        out = []
        for j in range(1, d + 1):
            lhs = 0
            for r in range(d + 1):
                lhs = lhs + self.C[r, j] * X[:, r: r + (N - 1) * d + 1: d]
            out.append(lhs - h * F[:, j - 1::d])
        return ca.horzcat(*out)

    def interpolate(self, X: np.ndarray, F: np.ndarray | None, tau: np.ndarray) -> np.ndarray:
        """the collocation polynomial of the columns of ``X`` (n, points) at normalised times
        ``tau`` (numpy); ``F`` (n, ndyn) the derivatives times the horizon (dX/dtau), used by
        the Hermite schemes"""
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
        N = self.N
        k = np.minimum((tau * N).astype(int), N - 1)
        s = tau * N - k  # in [0, 1]
        hN = 1.0 / N
        out = np.zeros((X.shape[0], len(tau)))
        if self.method == "trapezoidal":
            # quadratic: x(s) = x0 + h (f0 s + (f1 - f0) s^2 / 2), exact for the trapezoidal rule
            if F is None:
                return X[:, k] * (1 - s) + X[:, k + 1] * s
            x0, f0, f1 = X[:, k], F[:, k], F[:, k + 1]
            return x0 + hN * (f0 * s + (f1 - f0) * s * s / 2)
        if self.method == "hermite_simpson":
            i0 = 2 * k
            x0, f0, fm, f1 = X[:, i0], F[:, i0], F[:, i0 + 1], F[:, i0 + 2]
            # the cubic of Hermite-Simpson: its derivative is the quadratic through f0, fm, f1
            return x0 + hN * (f0 * s + (-3 * f0 + 4 * fm - f1) * s * s / 2 + (2 * f0 - 4 * fm + 2 * f1) * s ** 3 / 3)
        d, c = self.degree, self.c
        for r in range(d + 1):
            L = np.ones_like(s)
            for q in range(d + 1):
                if q != r:
                    L = L * (s - c[q]) / (c[r] - c[q])
            out += X[:, k * d + r] * L
        return out

    def interpolate_control(self, U: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """controls given at the dynamics points at normalised times ``tau``: piecewise linear
        (trapezoidal), quadratic (Hermite-Simpson), the Radau polynomial through the interval's
        collocation points (extrapolated on the first part of the interval)"""
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
        N = self.N
        k = np.minimum((tau * N).astype(int), N - 1)
        s = tau * N - k
        if self.method == "trapezoidal":
            return U[:, k] * (1 - s) + U[:, k + 1] * s
        if self.method == "hermite_simpson":
            u0, um, u1 = U[:, 2 * k], U[:, 2 * k + 1], U[:, 2 * k + 2]
            return u0 * (1 - s) * (1 - 2 * s) + um * 4 * s * (1 - s) + u1 * s * (2 * s - 1)
        d, c = self.degree, self.c[1:]
        out = np.zeros((U.shape[0], len(tau)))
        for r in range(d):
            L = np.ones_like(s)
            for q in range(d):
                if q != r:
                    L = L * (s - c[q]) / (c[r] - c[q])
            out += U[:, k * d + r] * L
        return out
