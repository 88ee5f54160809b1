"""Demonstrations: M trajectories of N samples each, input s and output eta (O).

Paper symbols: D = {{s_{n,m}, eta_{n,m}}_{n=1..N}}_{m=1..M}  ->  ``Demonstrations.s`` (M, N)
and ``Demonstrations.eta`` (M, N, O). The input is time (a scalar, strictly increasing
along each demonstration: ``s`` (M, N)) or a vector of I values (a state, any order:
``s`` (M, N, I), named by ``input_name``, a tuple of I names).

Files:
- ``.npz``: arrays ``s`` (M, N) or (M, N, I), ``eta`` (M, N, O), ``names`` (O,),
  ``input_name`` (a name, or I names).
- ``.csv``: one row per sample, columns ``demo, <input_name>, <name_1> .. <name_O>``; with
  a vector input, ``demo, in:<input_1> .. in:<input_I>, <name_1> .. <name_O>``: the
  leading columns whose names start with ``in:`` are the inputs.
"""
from __future__ import annotations

import csv
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kgrl_drake.kmp.errors import DemonstrationsFileError

# CSV header prefix of the columns of a vector input.
INPUT_PREFIX = "in:"


def _check_finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: non-finite value at index {tuple(int(i) for i in bad)}")


@dataclass(frozen=True)
class Demonstrations:
    """M demonstrations, each N samples of input ``s`` and output ``eta``.

    ``s`` (M, N) is a scalar input (time), strictly increasing along each demonstration;
    ``s`` (M, N, I) a vector input, with ``input_name`` a tuple of I names (default
    ``s0 .. s{I-1}``). ``input_name`` of a scalar input is one name (default ``t``)."""

    s: np.ndarray
    eta: np.ndarray
    names: tuple[str, ...] = field(default=())
    input_name: str | tuple[str, ...] = "t"

    def __post_init__(self) -> None:
        s = np.asarray(self.s, dtype=float)
        eta = np.asarray(self.eta, dtype=float)
        if s.ndim == 1:
            s = s[None, :]
        if eta.ndim == 2:
            eta = eta[None, :, :]
        if s.ndim not in (2, 3) or (s.ndim == 3 and s.shape[2] < 1):
            raise ValueError(f"s: expected shape (M, N) or (M, N, I), got {s.shape}")
        if eta.ndim != 3 or eta.shape[:2] != s.shape[:2]:
            raise ValueError(f"eta: expected shape (M, N, O) = {s.shape[:2] + ('O',)}, got "
                             f"{eta.shape}")
        if s.shape[0] < 1:
            raise ValueError("s: expected at least one demonstration, got 0")
        if s.shape[1] < 2:
            raise ValueError(f"s: each demonstration needs at least 2 samples, got {s.shape[1]}")
        _check_finite("s", s)
        _check_finite("eta", eta)
        if s.ndim == 2:
            steps = np.diff(s, axis=1)
            if np.any(steps <= 0):
                m, n = np.argwhere(steps <= 0)[0]
                raise ValueError(
                    f"s: input must be strictly increasing; demonstration {m} has s[{n + 1}]="
                    f"{s[m, n + 1]:g} <= s[{n}]={s[m, n]:g}")
        inputs = self._input_names(s)
        if isinstance(self.names, str):  # "xy" would be read as the names x and y
            raise ValueError(f"names: expected a sequence of names, got the string {self.names!r}")
        if not all(isinstance(n, str) for n in self.names):  # (1, 2) became ('1', '2')
            raise ValueError(f"names: expected strings, got {tuple(self.names)!r}")
        names = tuple(str(n) for n in self.names) or tuple(f"y{i}" for i in range(eta.shape[2]))
        if len(names) != eta.shape[2]:
            raise ValueError(f"names: expected {eta.shape[2]} output names, got {len(names)}")
        reserved = [n for n in names if n.startswith("in:") or n == "demo"]
        if reserved:  # the CSV format's own columns: the file would not load back
            raise ValueError(f"names: {reserved[0]!r} is reserved by the CSV format "
                             "(demo, in:<input>)")
        if len(set(names)) != len(names) or set(inputs) & set(names):
            raise ValueError(f"names: output names must be unique and differ from the input "
                             f"name(s) {inputs if s.ndim == 3 else inputs[0]!r}, got {names}")
        s.setflags(write=False)
        eta.setflags(write=False)
        object.__setattr__(self, "s", s)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "input_name", inputs if s.ndim == 3 else inputs[0])

    def _input_names(self, s: np.ndarray) -> tuple[str, ...]:
        """The input name(s), checked: one for (M, N), I for (M, N, I)."""
        given = self.input_name
        if s.ndim == 2:
            if not isinstance(given, str):
                raise ValueError(f"input_name: a scalar input s (M, N) has one name, got "
                                 f"{given!r}")
            inputs = (given,)
        else:
            I = s.shape[2]
            if isinstance(given, str):
                inputs = tuple(f"s{i}" for i in range(I)) if given == "t" else (given,)
            else:
                inputs = tuple(str(n) for n in given)
            if len(inputs) != I:
                raise ValueError(f"input_name: expected {I} names for the {I}-D input s, got "
                                 f"{len(inputs)}")
        for name in inputs:
            if not name or name == "demo" or name.startswith(INPUT_PREFIX):
                raise ValueError(f"input_name: must be non-empty names other than 'demo', "
                                 f"not starting with {INPUT_PREFIX!r}, got {given!r}")
        if len(set(inputs)) != len(inputs):
            raise ValueError(f"input_name: names must be unique, got {inputs}")
        return inputs

    @property
    def n_demos(self) -> int:
        return self.s.shape[0]

    @property
    def n_samples(self) -> int:
        return self.s.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.eta.shape[2]

    @property
    def input_dim(self) -> int | None:
        """I for a vector input s (M, N, I), None for a scalar input s (M, N)."""
        return None if self.s.ndim == 2 else self.s.shape[2]

    @property
    def input_names(self) -> tuple[str, ...]:
        """The input name(s) as a tuple (one for a scalar input)."""
        return (self.input_name,) if isinstance(self.input_name, str) else self.input_name

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """All samples as ``(s (M*N,) or (M*N, I), eta (M*N, O))``, the GMM's training
        data."""
        s = self.s.reshape(-1) if self.s.ndim == 2 else self.s.reshape(-1, self.s.shape[2])
        return s, self.eta.reshape(-1, self.n_outputs)

    def mean(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample-wise mean over demonstrations: ``(s (N,) or (N, I), eta (N, O))``."""
        return self.s.mean(axis=0), self.eta.mean(axis=0)

    def with_derivatives(self) -> "Demonstrations":
        """The same demonstrations with outputs ``[eta, d eta/ds]`` (2 O columns named
        ``<name>`` and ``d_<name>``), derivatives by second-order finite differences along
        each demonstration (``numpy.gradient``). A GMM/GMR on these gives the mu/sigma that
        ``LcNsKmp(..., with_velocity=True)`` expects. Scalar (time) inputs only."""
        if self.s.ndim == 3:
            raise ValueError(f"s: derivatives d eta/ds need a scalar input (M, N), got the "
                             f"{self.s.shape[2]}-D input {self.s.shape}")
        d = np.stack([np.gradient(self.eta[m], self.s[m], axis=0) for m in range(self.n_demos)])
        return Demonstrations(self.s, np.concatenate([self.eta, d], axis=2),
                              self.names + tuple(f"d_{n}" for n in self.names), self.input_name)

    # ---- files -----------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``.npz`` or ``.csv`` (by suffix). Atomic: an existing file is only
        replaced once the new one is completely written."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".csv"):
            raise ValueError(f"path: unsupported suffix {path.suffix!r}; use .npz or .csv")
        from kgrl_drake.fileio import atomic_path

        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            if suffix == ".npz":
                np.savez(tmp, s=self.s, eta=self.eta, names=np.array(self.names),
                         input_name=np.array(self.input_name))
            else:
                vector = self.s.ndim == 3
                inputs = [INPUT_PREFIX + n for n in self.input_names] if vector \
                    else [self.input_name]
                s3 = self.s if vector else self.s[:, :, None]
                with open(tmp, "w", newline="") as f:
                    w = csv.writer(f)
                    w.writerow(["demo", *inputs, *self.names])
                    for m in range(self.n_demos):
                        for n in range(self.n_samples):
                            w.writerow([m, *(repr(float(v)) for v in s3[m, n]),
                                        *(repr(float(v)) for v in self.eta[m, n])])
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Demonstrations":
        """Read a ``.npz`` or ``.csv`` file written by :meth:`save` (or by hand, see the
        module docstring). A file that cannot be read raises
        :class:`~kgrl_drake.kmp.errors.DemonstrationsFileError` naming it."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"demonstrations file not found: {path}")
        if path.is_dir():
            raise DemonstrationsFileError(str(path), "is a directory, not a demonstrations "
                                                     "file (.npz or .csv)")
        suffix = path.suffix.lower()
        if suffix == ".npz":
            arrays = cls._read_npz(path)
        elif suffix == ".csv":
            arrays = cls._read_csv(path)
        else:
            raise DemonstrationsFileError(str(path), f"unsupported suffix {path.suffix!r}; use "
                                                     f".npz or .csv")
        try:
            return cls(*arrays)
        except ValueError as err:
            raise DemonstrationsFileError(str(path), str(err)) from None

    @staticmethod
    def _read_npz(path: Path):
        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ValueError("a single .npy array, not an .npz archive")
            with data:
                for key in ("s", "eta"):
                    if key not in data:
                        raise DemonstrationsFileError(str(path), f"missing array {key!r}")
                names = tuple(str(n) for n in data["names"]) if "names" in data else ()
                input_name = "t"
                if "input_name" in data:
                    raw = data["input_name"]
                    input_name = str(raw) if raw.ndim == 0 else tuple(str(n) for n in raw)
                return np.array(data["s"]), np.array(data["eta"]), names, input_name
        except DemonstrationsFileError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as err:
            why = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise DemonstrationsFileError(
                str(path), f"not a readable .npz archive of demonstrations (empty, truncated "
                           f"or not NumPy data: {why})") from None

    @staticmethod
    def _read_csv(path: Path):
        try:
            # utf-8-sig: a CSV saved by Excel starts with a byte-order mark
            with open(path, newline="", encoding="utf-8-sig") as f:
                rows = list(csv.reader(f))
        except (UnicodeDecodeError, csv.Error) as err:
            raise DemonstrationsFileError(
                str(path), f"not a text CSV file ({type(err).__name__}: "
                           f"{str(err).splitlines()[0]})") from None
        if not rows or len(rows[0]) < 3 or rows[0][0] != "demo":
            raise DemonstrationsFileError(
                str(path), "header must be 'demo, <input>, <output columns...>' (or "
                           f"'demo, {INPUT_PREFIX}<input 1>, {INPUT_PREFIX}<input 2>, ..., "
                           "<output columns...>')")
        header = rows[0]
        marked = [h.startswith(INPUT_PREFIX) for h in header]
        n_in = next((j for j in range(1, len(header)) if not marked[j]), len(header)) - 1
        if any(marked[1 + n_in:]):
            j = marked.index(True, 1 + n_in)
            raise DemonstrationsFileError(
                str(path), f"column {j + 1} ({header[j]!r}): input columns "
                           f"({INPUT_PREFIX}...) must come right after 'demo'")
        vector = n_in > 0
        n_in = max(n_in, 1)
        if len(header) < 2 + n_in:
            raise DemonstrationsFileError(str(path), "no output columns after the inputs")
        body = [(line, r) for line, r in enumerate(rows[1:], start=2) if r]  # file rows
        if not body:
            raise DemonstrationsFileError(str(path), "no data rows after the header")
        table = np.empty((len(body), len(header)))
        for k, (line, r) in enumerate(body):
            if len(r) != len(header):
                raise DemonstrationsFileError(
                    str(path), f"row {line} has {len(r)} columns, the header has "
                               f"{len(header)}")
            for j, v in enumerate(r):
                try:
                    table[k, j] = float(v)
                except ValueError:
                    raise DemonstrationsFileError(
                        str(path), f"row {line}, column {j + 1} ({header[j]!r}): "
                                   f"{v!r} is not a number") from None
        if not np.all(np.isfinite(table[:, 0])) or np.any(table[:, 0] != np.round(table[:, 0])):
            raise DemonstrationsFileError(str(path), "column 'demo' must hold integer "
                                                     "demonstration ids")
        demo_ids = table[:, 0].astype(int)
        ids = np.unique(demo_ids)
        counts = [int(np.sum(demo_ids == i)) for i in ids]
        if len(set(counts)) != 1:
            raise DemonstrationsFileError(str(path), f"demonstrations have different "
                                                     f"lengths {counts}")
        if vector:
            s = np.stack([table[demo_ids == i, 1:1 + n_in] for i in ids])
            inputs = tuple(h[len(INPUT_PREFIX):] for h in header[1:1 + n_in])
        else:
            s = np.stack([table[demo_ids == i, 1] for i in ids])
            inputs = header[1]
        eta = np.stack([table[demo_ids == i, 1 + n_in:] for i in ids])
        return s, eta, tuple(header[1 + n_in:]), inputs
