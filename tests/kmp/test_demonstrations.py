"""Demonstrations container: validation, npz/CSV round trips, atomic saves, bad files."""
import re

import numpy as np
import pytest

from kgrl_drake.kmp import Demonstrations
from kgrl_drake.kmp.errors import DemonstrationsFileError


def _demos(M=3, N=20, O=2, seed=0):
    rng = np.random.default_rng(seed)
    s = np.tile(np.linspace(0, 2, N), (M, 1)) + 0.01 * np.arange(M)[:, None]
    eta = rng.normal(size=(M, N, O)).cumsum(axis=1)
    return Demonstrations(s, eta, names=tuple(f"p{i}" for i in range(O)))


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_round_trip_is_exact(tmp_path, suffix):
    d = _demos()
    path = d.save(tmp_path / f"sub/demos{suffix}")
    e = Demonstrations.load(path)
    np.testing.assert_array_equal(e.s, d.s)
    np.testing.assert_array_equal(e.eta, d.eta)          # repr(float) keeps every bit
    assert e.names == ("p0", "p1") and e.input_name == "t"


def test_a_csv_with_a_byte_order_mark_loads(tmp_path):
    """Excel writes UTF-8 CSVs with a BOM; the header check read it as part of "demo"."""
    d = _demos(M=2, N=3, O=1)
    path = d.save(tmp_path / "d.csv")
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    np.testing.assert_array_equal(Demonstrations.load(path).eta, d.eta)


def test_csv_layout_and_accessors(tmp_path):
    d = _demos(M=2, N=3, O=1)
    text = d.save(tmp_path / "d.csv").read_text().splitlines()
    assert text[0] == "demo,t,p0" and len(text) == 1 + 6
    assert text[4].startswith("1,")
    s, eta = d.stacked()
    assert s.shape == (6,) and eta.shape == (6, 1)
    sm, em = d.mean()
    np.testing.assert_allclose(sm, d.s.mean(axis=0))
    assert (d.n_demos, d.n_samples, d.n_outputs) == (2, 3, 1)
    with pytest.raises(ValueError):
        d.s[0, 0] = 5.0                                   # read-only arrays


def test_single_demo_2d_input_is_promoted():
    d = Demonstrations(np.linspace(0, 1, 5), np.zeros((5, 2)))
    assert d.s.shape == (1, 5) and d.eta.shape == (1, 5, 2) and d.names == ("y0", "y1")


@pytest.mark.parametrize("kwargs,pattern", [
    (dict(s=np.zeros((2, 3, 1, 1))), r"^s: expected shape \(M, N\) or \(M, N, I\)"),
    (dict(eta=np.zeros((2, 4, 2))), r"^eta: expected shape \(M, N, O\)"),
    (dict(s=np.array([[0.0, 1.0, 1.0], [0, 1, 2]])), r"^s: input must be strictly increasing; "
                                                     r"demonstration 0 has s\[2\]=1 <= s\[1\]=1"),
    (dict(eta=np.where(np.arange(3)[None, :, None] == 1, np.nan, np.zeros((2, 3, 2)))),
     r"^eta: non-finite value at index \(0, 1, 0\)"),
    (dict(names=("a",)), r"^names: expected 2 output names, got 1"),
    (dict(names=("a", "a")), r"^names: output names must be unique"),
    (dict(names=("t", "b")), r"^names: output names must be unique and differ from the input"),
    (dict(s=np.zeros((2, 1)), eta=np.zeros((2, 1, 2))), r"^s: each demonstration needs at least 2"),
])
def test_validation_names_the_field(kwargs, pattern):
    args = dict(s=np.tile([0.0, 1.0, 2.0], (2, 1)), eta=np.zeros((2, 3, 2)))
    args.update(kwargs)
    with pytest.raises(ValueError, match=pattern):
        Demonstrations(**args)


def test_failed_save_keeps_the_existing_file(tmp_path, monkeypatch):
    path = _demos(seed=1).save(tmp_path / "keep.npz")
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        _demos(seed=2).save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.npz"]    # no temp left


@pytest.mark.parametrize("content,pattern", [
    ("", r"header must be"),
    ("demo,t,y\n", r"no data rows"),
    ("demo,t,y\n0,0.0,1.0\n0,1.0\n", r"row 3 has 2 columns, the header has 3"),
    ("demo,t,y\n0,0.0,abc\n0,1.0,2\n", r"row 2, column 3 \('y'\): 'abc' is not a number"),
    ("demo,t,y\n0,0.0,1\n0,x1,2\n", r"row 3, column 2 \('t'\): 'x1' is not a number"),
    ("demo,t,y\n0,0,1\n0,1,1\n1,0,1\n", r"different lengths \[2, 1\]"),
    ("demo,t,y\n0.5,0,1\n0.5,1,1\n", r"integer demonstration ids"),
    ("time,t,y\n0,0,1\n", r"header must be"),
])
def test_bad_csv_files(tmp_path, content, pattern):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(DemonstrationsFileError, match=f"^{re.escape(str(path))}: .*{pattern}"):
        Demonstrations.load(path)


def _truncated_npz(path):
    _demos().save(path)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])


@pytest.mark.parametrize("name,make,pattern", [
    ("empty.npz", lambda p: p.write_bytes(b""), "not a readable .npz archive"),
    ("cut.npz", _truncated_npz, "not a readable .npz archive"),
    ("garbage.npz", lambda p: p.write_bytes(bytes(range(256)) * 8), "not a readable .npz"),
    ("one.npz", lambda p: np.save(open(p, "wb"), np.zeros(3)), "not a readable .npz"),
    ("binary.csv", lambda p: p.write_bytes(b"\xff\xfe\x00\x81" * 64), "not a text CSV file"),
    ("nul.csv", lambda p: p.write_bytes(b"demo,t,y\n0,\x00,1\n"),
     r"row 2, column 2 ('t'): '\x00' is not a number"),
    ("folder.npz", lambda p: p.mkdir(), "is a directory"),
    ("folder", lambda p: p.mkdir(), "is a directory"),
    ("shape.npz", lambda p: np.savez(p, s=np.zeros((2, 3)), eta=np.zeros((2, 4, 1))),
     r"eta: expected shape"),
])
def test_unreadable_files_give_one_line_naming_the_file(tmp_path, name, make, pattern):
    path = tmp_path / name
    make(path)
    with pytest.raises(DemonstrationsFileError) as err:
        Demonstrations.load(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and pattern in msg and "\n" not in msg, msg
    assert isinstance(err.value, ValueError)


def test_bad_paths(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        Demonstrations.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match=r"^path: unsupported suffix '.txt'"):
        _demos().save(tmp_path / "d.txt")
    np.savez(tmp_path / "noeta.npz", s=np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r"missing array 'eta'"):
        Demonstrations.load(tmp_path / "noeta.npz")


def test_with_derivatives_appends_exact_derivatives_of_a_quadratic():
    t = np.linspace(0, 1, 11)
    d = Demonstrations(np.stack([t, t]), np.stack([np.column_stack([t ** 2, 3 * t])] * 2),
                       names=("x", "y"))
    dv = d.with_derivatives()
    assert dv.names == ("x", "y", "d_x", "d_y") and dv.n_outputs == 4
    np.testing.assert_allclose(dv.eta[0, 1:-1, 2], 2 * t[1:-1], atol=1e-12)
    np.testing.assert_allclose(dv.eta[1, :, 3], 3.0, atol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"s": np.zeros((0, 5)), "eta": np.zeros((0, 5, 2))}, "^s: expected at least one demonstration"),
    ({"names": ("in:x", "c")}, "^names: 'in:x' is reserved by the CSV format"),
    ({"names": ("demo", "c")}, "^names: 'demo' is reserved"),
    ({"names": "xy"}, "^names: expected a sequence of names, got the string 'xy'"),
])
def test_demonstrations_that_could_not_be_saved_and_loaded_are_refused(kwargs, message):
    base = {"s": np.tile(np.linspace(0, 1, 5), (2, 1)), "eta": np.zeros((2, 5, 2))}
    with pytest.raises(ValueError, match=message):
        Demonstrations(**{**base, **kwargs})
