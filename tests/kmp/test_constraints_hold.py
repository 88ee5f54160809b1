"""For random xi, the LC-NS-KMP constraints hold at every reference point (to 1e-6)."""
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kgrl_drake.kmp import LcNsKmp, RecedingHorizonStepper

N, O = 40, 2
S = np.linspace(0, 4, N)
MU = np.column_stack([np.sin(2 * S), 0.4 * S - 0.5])
SIGMA = (0.005 + 0.2 * np.exp(-3 * (S - 2) ** 2))[:, None, None] * np.eye(O)[None]
# A rectangle (paper Fig. 2 A2/A3) and a slanted half-plane that varies along s.
G = np.zeros((N, 5, O))
G[:, :4] = np.vstack([np.eye(O), -np.eye(O)])
C = np.tile([-0.7, -0.6, -0.7, -0.6], (N, 1)).astype(float)
G[:, 4] = [1.0, 1.0]
C = np.column_stack([C, -0.9 + 0.1 * np.sin(S)])
MODEL = LcNsKmp(S, MU, SIGMA, lam=1.0, beta=2.0, G=G, c=C)
STEPPER = RecedingHorizonStepper(S, MU, SIGMA, horizon=10, beta=2.0, G=G, c=C)

xi_arrays = arrays(float, (2, O), elements=st.floats(-5, 5, allow_nan=False))


@settings(max_examples=15, derandomize=True)
@given(xi=xi_arrays, s_xi=st.lists(st.floats(0.0, 4.0), min_size=2, max_size=2, unique=True)
       .filter(lambda v: abs(v[0] - v[1]) > 0.05))
def test_constraints_hold_at_every_reference_point(xi, s_xi):
    eta = MODEL.predict(S, xi=xi, s_xi=np.array(s_xi))
    residual = np.einsum("nfo,no->nf", G, eta) - C
    assert residual.min() >= -1e-6, residual.min()


@settings(max_examples=10, derandomize=True)
@given(seed=st.integers(0, 2 ** 31 - 1), scale=st.floats(0.1, 10.0))
def test_stepper_commands_hold_constraints_for_random_xi(seed, scale):
    rng = np.random.default_rng(seed)
    for n in range(0, N, 4):
        res = STEPPER.step(n, MU[n] + scale * rng.normal(size=O))
        assert res.solved
        assert (G[n] @ res.command - C[n]).min() >= -1e-6


def test_rows_hold_in_the_outputs_units_whatever_their_length():
    """g^T eta >= c and (1e-8 g)^T eta >= 1e-8 c are one constraint: the tolerance is on
    the row's value per unit |g|, so the tiny copy is not held to a 1e-7 / 1e-8 slack."""
    for solver in ("osqp", "active-set"):
        for working_set in (True, False):
            outputs = []
            for scale in (1.0, 1e-8, 1e8):
                model = LcNsKmp(S, MU, SIGMA, lam=1.0, G=scale * G, c=scale * C, solver=solver,
                                working_set=working_set)
                eta = model.predict(S)
                unit = np.linalg.norm(G, axis=2)
                assert ((np.einsum("nfo,no->nf", G, eta) - C) / unit).min() >= -1e-7
                outputs.append(eta)
            np.testing.assert_allclose(outputs[1], outputs[0], atol=1e-9)
            np.testing.assert_allclose(outputs[2], outputs[0], atol=1e-9)
