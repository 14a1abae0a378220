"""Butcher and Rosenbrock tableaus as plain arrays (a method is its tableau, as in SciPy's ``rk.py``).

* ``DOP853``: Dormand-Prince 8(5,3), Hairer, Norsett & Wanner, Solving ODE I, sec. II.10 (the
  coefficients SciPy ships in ``scipy.integrate._ivp.dop853_coefficients``, copied in ``tableau_data``).
* ``DOPRI5``: Dormand-Prince 5(4) with FSAL (SciPy's ``RK45`` tableau).
* ``RODAS4``: Hairer & Wanner, Solving ODE II, sec. VI.4 (code RODAS): 6-stage stiffly accurate,
  L-stable Rosenbrock method of order 4 with an embedded order-3 solution, in the transformed form
      (I/(gamma h) - J) k_i = f(t + c_i h, y + sum_j a_ij k_j) + sum_j (g_ij / h) k_j + h d_i f_t,
      y1 = y + sum_i b_i k_i,  error estimate k_6.
"""
from __future__ import annotations

import numpy as np

from . import tableau_data as _t


class DOP853:
    order = 8
    error_order = 7                  # exponent of SciPy's blended 5th/3rd order estimate
    n_stages = 12
    A = np.ascontiguousarray(_t.DOP853_A[:12, :12])
    B = np.ascontiguousarray(_t.DOP853_B)
    C = np.ascontiguousarray(_t.DOP853_C[:12])
    E3 = np.ascontiguousarray(_t.DOP853_E3)
    E5 = np.ascontiguousarray(_t.DOP853_E5)
    A_EXTRA = np.ascontiguousarray(_t.DOP853_A[13:, :16])    # 3 more stages for the order-7 dense output
    C_EXTRA = np.ascontiguousarray(_t.DOP853_C[13:])
    D = np.ascontiguousarray(_t.DOP853_D)


class DOPRI5:
    order = 5
    error_order = 4
    n_stages = 6
    A = np.ascontiguousarray(_t.DOPRI5_A, dtype=float)
    B = np.ascontiguousarray(_t.DOPRI5_B, dtype=float)
    C = np.ascontiguousarray(_t.DOPRI5_C, dtype=float)
    E = np.ascontiguousarray(_t.DOPRI5_E, dtype=float)
    P = np.ascontiguousarray(_t.DOPRI5_P, dtype=float)       # free order-4 dense output


def _rodas4():
    a = np.zeros((6, 6))
    a[1, 0] = 1.544
    a[2, 0], a[2, 1] = 0.9466785280815826, 0.2557011698983284
    a[3, 0], a[3, 1], a[3, 2] = 3.314825187068521, 2.896124015972201, 0.9986419139977817
    a[4, :4] = [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950]
    a[5, :4] = a[4, :4]
    a[5, 4] = 1.0
    g = np.zeros((6, 6))
    g[1, 0] = -5.6688
    g[2, :2] = [-2.430093356833875, -0.2063599157091915]
    g[3, :3] = [-0.1073529058151375, -9.594562251023355, -20.47028614809616]
    g[4, :4] = [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160]
    g[5, :5] = [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
                -6.058818238834054]
    b = np.array([a[4, 0], a[4, 1], a[4, 2], a[4, 3], 1.0, 1.0])
    e = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    c = np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0])
    d = np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0])
    return a, g, b, e, c, d


class RODAS4:
    order = 4
    error_order = 3
    n_stages = 6
    gamma = 0.25
    A, G, B, E, C, D = _rodas4()
