"""`kgrl demos --task bnc` writes 5 x 400 x 6 demonstrations that load back and lock."""
import numpy as np

from kgrl_drake.cli import main as kgrl
from kgrl_drake.kmp import Demonstrations


def test_kgrl_demos_writes_a_loadable_file(tmp_path):
    out = tmp_path / "bnc_demos.npz"
    # The gantry driver keeps this test fast; test_bnc.py runs the arm.
    assert kgrl(["demos", "--task", "bnc", "--n", "5", "--seed", "3", "--driver", "gantry",
                 "--out", str(out)]) == 0
    demos = Demonstrations.load(out)
    assert (demos.n_demos, demos.n_samples, demos.n_outputs) == (5, 400, 6)
    assert demos.names == ("x", "y", "z", "a_z", "a_y", "a_x")
    eta = demos.eta
    # Each starts well above the jack, twisted near the slot entry, and ends at the locked
    # pose (the target frame): seated and turned to the slot end.
    assert np.all(eta[:, 0, 2] < -0.02)
    assert np.all(np.abs(eta[:, 0, 3] + np.pi / 2) < np.radians(20))
    np.testing.assert_allclose(eta[:, -1, :3], 0.0, atol=5e-4)
    np.testing.assert_allclose(eta[:, -1, 3], 0.0, atol=np.radians(3))
    # Human-like variation: the demonstrations differ.
    assert np.std(eta[:, 0, 0]) > 1e-3
    assert np.all(np.diff(demos.s, axis=1) > 0)


def test_kgrl_demos_rejects_bad_suffix(tmp_path, capsys):
    assert kgrl(["demos", "--task", "bnc", "--out", str(tmp_path / "d.txt")]) == 2
    assert "--out" in capsys.readouterr().err
