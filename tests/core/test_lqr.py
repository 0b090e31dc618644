"""core.lqr.dlqr against python-control, and the Riccati equation residual."""

import control
import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from core.expert import DEFAULT_Q
from core.lqr import dlqr
from core.plant import PlanarQuadrotor


def random_system(seed, n=5, m=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) * 0.6
    B = rng.standard_normal((n, m))
    C = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(n)])
    assert np.linalg.matrix_rank(C) == n
    G = rng.standard_normal((n, n))
    Q = G @ G.T + 0.1 * np.eye(n)
    H = rng.standard_normal((m, m))
    R = H @ H.T + 0.5 * np.eye(m)
    return A, B, Q, R


def cases():
    plant = PlanarQuadrotor()
    yield "default plant", plant.A, plant.B, DEFAULT_Q, np.eye(2)
    yield "random", *random_system(7)


@pytest.mark.parametrize("name,A,B,Q,R", list(cases()), ids=lambda v: v if isinstance(v, str) else "")
def test_dlqr_equals_python_control(name, A, B, Q, R):
    K = dlqr(A, B, Q, R)
    K_ctrl = -np.asarray(control.dlqr(A, B, Q, R)[0])
    err = np.linalg.norm(K - K_ctrl) / np.linalg.norm(K_ctrl)
    print(f"\n[lqr] {name}: |K - (-control.dlqr)| / |K| = {err:.2e}")
    assert err < 1e-9


@pytest.mark.parametrize("name,A,B,Q,R", list(cases()), ids=lambda v: v if isinstance(v, str) else "")
def test_dlqr_riccati_residual_and_stability(name, A, B, Q, R):
    K = dlqr(A, B, Q, R)
    Acl = A + B @ K
    assert np.max(np.abs(np.linalg.eigvals(Acl))) < 1
    # Value of the policy u = K x (closed-loop Lyapunov), then the DARE / optimality residual.
    P = solve_discrete_lyapunov(Acl.T, Q + K.T @ R @ K)
    dare = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A) + Q
    assert np.linalg.norm(dare) / np.linalg.norm(P) < 1e-8
    K_greedy = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    assert np.linalg.norm(K - K_greedy) / np.linalg.norm(K) < 1e-8


@pytest.mark.parametrize("bad,name", [
    (dict(A=np.zeros((6, 5))), "A"),
    (dict(B=np.zeros((5, 2))), "B"),
    (dict(Q=np.eye(5)), "Q"),
    (dict(R=np.eye(3)), "R"),
    (dict(Q=np.full((6, 6), np.nan)), "Q"),
])
def test_dlqr_shape_errors_name_the_matrix(bad, name):
    plant = PlanarQuadrotor()
    args = dict(A=plant.A, B=plant.B, Q=DEFAULT_Q, R=np.eye(2))
    args.update(bad)
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        dlqr(**args)
