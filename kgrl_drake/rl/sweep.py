"""Sweeps of ``kgrl train`` runs on Ray: one Ray task per (task, method, seed).

:func:`run_sweep` runs every :class:`Trial` as a Ray task that starts the resumable
``kgrl train`` command as a subprocess into ``out/<method>_seed<S>/``. A subprocess per
trial keeps each run's Drake simulator, torch threads and RNG states to itself, and makes
the trial's fault tolerance the trainer's own: ``kgrl train`` checkpoints at episode
boundaries and, rerun on the same folder, drops the rows written after its last
checkpoint and continues from it. So

- a trial whose Ray worker dies (or whose trainer is killed by a signal) is retried by
  Ray, up to ``max_retries`` times, and the retry resumes from the last checkpoint;
- killing the driver and rerunning the same sweep resumes every trial (finished trials
  return at once);
- each episode is in ``episodes.csv`` exactly once, and the summary checks that every
  trial ends with exactly its episode budget of rows;
- a trial that fails (a non-zero exit, or retries exhausted) does not stop the others;
  the summary names it with the end of its log.

Without ``address`` a local Ray starts on this machine (the embedded default: no server to
set up, no dashboard, a small object store: the trials pass only file names and exit
codes). ``address="auto"`` joins the cluster of this node, ``"ray://host:10001"`` a
remote one through Ray Client; there ``out`` must be a folder that every node sees. With
no ``address``, ``RAY_ADDRESS`` is used when set, as ``ray.init`` does. An address that
does not accept a TCP connection is refused at once (:func:`check_reachable`).

Each trial logs to ``out/logs/<name>.log`` (appended across attempts) and the summary goes
to ``out/sweep.json``.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterator, Sequence

from kgrl_drake.fileio import atomic_write_text
from kgrl_drake.kmp._checks import check_seed
from kgrl_drake.rl.algos import is_integer
from kgrl_drake.rl.episodes import read_episodes

#: The object store holds only the trials' small results.
OBJECT_STORE_BYTES = 80 * 1024 ** 2
#: How long a retried trial waits for its killed predecessor to release the run folder.
LOCK_WAIT_S = 60.0
SWEEP_MARK = "== sweep start\n"
#: How long a cluster address gets to accept a TCP connection before ``ray.init``: Ray
#: itself retries an address where nothing listens for minutes (over 200 s measured).
CONNECT_TIMEOUT_S = 10.0


class SweepError(ValueError):
    """A sweep's settings are wrong; the message names the field."""


@dataclasses.dataclass(frozen=True)
class Trial:
    """One ``kgrl train`` run of a sweep.

    ``args`` are further ``kgrl train`` arguments, e.g. ``("--hyperparams", "hp.yml",
    "--set", "batch_size=128", "--checkpoint-every", "5")``. ``name`` is the run folder
    under the sweep's ``out`` (default ``<method>_seed<seed>``).
    """

    task: str
    method: str
    seed: int
    episodes: int
    args: tuple[str, ...] = ()
    name: str = ""

    def __post_init__(self):
        if not is_integer(self.episodes, 1):
            raise SweepError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        try:
            check_seed("seed", self.seed)
        except ValueError as err:  # a Trial's errors are SweepErrors
            raise SweepError(str(err)) from None
        if not self.name:
            object.__setattr__(self, "name", f"{self.method}_seed{self.seed}")
        if Path(self.name).is_absolute() or ".." in Path(self.name).parts:
            raise SweepError(f"name must be a folder inside the sweep's out, got {self.name!r}")
        object.__setattr__(self, "args", tuple(str(a) for a in self.args))

    def command(self, out: Path) -> list[str]:
        return [sys.executable, "-m", "kgrl_drake.cli", "train", "--task", self.task,
                "--method", self.method, "--episodes", str(self.episodes), "--seed", str(self.seed),
                "--out", str(out / self.name), "--quiet", *self.args]


@dataclasses.dataclass
class TrialResult:
    trial: Trial
    run_dir: Path
    ok: bool
    episodes_done: int
    attempts: int
    wall_s: float
    error: str | None = None

    def to_dict(self) -> dict:
        return {"name": self.trial.name, "task": self.trial.task, "method": self.trial.method,
                "seed": self.trial.seed, "episodes": self.trial.episodes, "run_dir": str(self.run_dir),
                "ok": self.ok, "episodes_done": self.episodes_done, "attempts": self.attempts,
                "wall_s": self.wall_s, "error": self.error}


@dataclasses.dataclass
class SweepSummary:
    results: list[TrialResult]
    wall_s: float

    @property
    def failed(self) -> list[TrialResult]:
        return [r for r in self.results if not r.ok]

    @property
    def ok(self) -> bool:
        return not self.failed

    def to_dict(self) -> dict:
        return {"ok": self.ok, "wall_s": self.wall_s, "failed": [r.trial.name for r in self.failed],
                "trials": [r.to_dict() for r in self.results]}

    def lines(self) -> list[str]:
        out = [f"{len(self.results) - len(self.failed)}/{len(self.results)} trials finished "
               f"in {self.wall_s:.0f} s"]
        for r in self.results:
            state = "ok" if r.ok else "FAILED"
            out.append(f"  {r.trial.name}: {state}, {r.episodes_done}/{r.trial.episodes} episodes, "
                       f"{r.attempts} attempt(s), {r.wall_s:.0f} s")
        for r in self.failed:
            out.append(f"failed: {r.trial.name}: {r.error}")
        return out


class TrialKilled(RuntimeError):
    """The trainer died from a signal: the trial is retried (it resumes)."""


def _die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` that makes the trainer die with the Ray worker (Linux's
    PR_SET_PDEATHSIG), so that a retry of a trial whose worker was killed never races an
    orphaned trainer for the run folder. libc is loaded here, in the parent: the child
    only makes the one call between fork and exec."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl
    return lambda: prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG


def _wait_for_run_dir(run_dir: Path, timeout: float) -> None:
    """Wait until no trainer holds the run folder's lock (a killed attempt's trainer may
    still be exiting)."""
    import fcntl

    lock = run_dir / ".lock"
    deadline = time.monotonic() + timeout
    while lock.is_file():
        with lock.open("a") as handle:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                if time.monotonic() > deadline:
                    return  # the trainer reports the folder as in use
                time.sleep(0.2)
                continue
            fcntl.flock(handle, fcntl.LOCK_UN)
            return


def _log_path(out: Path, trial: Trial, suffix: str = ".log") -> Path:
    """``out/logs/<name><suffix>``: the trial's log (appended by every attempt) or the
    ``.pid`` file holding the current attempt's Ray worker and trainer process ids."""
    return out / "logs" / (trial.name.replace(os.sep, "_") + suffix)


def _tail(path: Path, lines: int = 6) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except FileNotFoundError:
        return ""
    return " | ".join(text[-lines:])


def run_trial(trial: Trial, out: str, env: dict[str, str], cwd: str | None) -> dict:
    """Run one trial's ``kgrl train`` to the end (the body of the Ray task)."""
    out_path = Path(out)
    logs = out_path / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    log_path = _log_path(out_path, trial)
    run_dir = out_path / trial.name
    _wait_for_run_dir(run_dir, LOCK_WAIT_S)
    started = time.monotonic()
    with log_path.open("a") as log:
        log.write(f"== attempt on {os.uname().nodename}, worker pid {os.getpid()}: "
                  f"{' '.join(trial.command(out_path))}\n")
        log.flush()
        child_env = {**os.environ, **env}
        if cwd is not None and not Path(cwd).is_dir():
            cwd = None
        proc = subprocess.Popen(trial.command(out_path), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=child_env, cwd=cwd,
                                preexec_fn=_die_with_parent())
        atomic_write_text(_log_path(out_path, trial, ".pid"), f"{os.getpid()} {proc.pid}\n")
        code = proc.wait()
        log.write(f"== exit code {code} after {time.monotonic() - started:.1f} s\n")
    if code < 0:
        raise TrialKilled(f"{trial.name}: the trainer was killed by signal {-code}")
    return {"code": code, "wall_s": time.monotonic() - started, "log_tail": _tail(log_path)}


def _episodes_done(run_dir: Path) -> int:
    try:
        return len(read_episodes(run_dir / "episodes.csv"))
    except (OSError, ValueError):  # no run yet, or the run path is not a folder (the trial names why)
        return 0


def check_reachable(address: str) -> None:
    """Refuse a cluster address that does not accept a TCP connection, in one line.
    ``auto`` and ``local`` are Ray's own (it answers them at once), and so are the schemes
    of other Ray Client providers (``name://...``), which are passed on unchecked; anything
    else is ``HOST:PORT`` (a GCS) or ``ray://HOST:PORT`` (a Ray Client server)."""
    scheme, sep, rest = address.partition("://")
    if address in ("auto", "local") or (sep and scheme != "ray"):
        return
    host, colon, port = (rest if sep else address).rpartition(":")
    if not colon or not host or "/" in host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SweepError(f"address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as err:
        raise SweepError(f"address {address!r}: cannot connect to a Ray cluster (nothing "
                         f"answers at {host}:{port}: {err.strerror or err})") from None


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[None]:
    """Connect to Ray for a sweep: reuse an initialised Ray, join ``address``, or start a
    local one with ``num_cpus`` (default: this machine's); shut down only what it started."""
    import ray

    if ray.is_initialized():
        yield
        return
    kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
    # ray.init reads RAY_ADDRESS when given no address, as a Ray user expects: the same
    # here, and the address it names is checked like one given.
    from_env = address is None and bool(os.environ.get("RAY_ADDRESS"))
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is None:
        kwargs.update(num_cpus=num_cpus or os.cpu_count() or 1, object_store_memory=OBJECT_STORE_BYTES)
    elif num_cpus is not None:
        raise SweepError("num_cpus applies to a local Ray only, not with an address"
                         + (" (RAY_ADDRESS is set)" if from_env else ""))
    else:
        check_reachable(address)
    # Workers inherit the driver's import path (a local Ray; a cluster's nodes need the
    # package installed).
    # A local Ray starts its workers 15 nice levels below the driver; here the workers do
    # the sweep's work, so they keep the driver's priority (measured: beside other jobs a
    # niced trainer ran 16x slower). The user's own RAY_worker_niceness wins; the variable
    # is read when the local Ray starts, and restored after.
    niceness = "RAY_worker_niceness"
    own = os.environ.get(niceness)
    if address is None and own is None:
        os.environ[niceness] = "0"
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as err:
        if address is None and not isinstance(err, ConnectionError):
            raise
        raise SweepError(f"address {address!r}: cannot connect to a Ray cluster "
                         f"({' '.join(str(err).split())})") from None
    finally:
        if own is None:
            os.environ.pop(niceness, None)
    try:
        yield
    finally:
        ray.shutdown()


def run_sweep(trials: Sequence[Trial], out: str | Path, *, address: str | None = None,
              cpus_per_trial: float = 1, num_cpus: int | None = None, max_retries: int = 3,
              log: Callable[[str], None] | None = print) -> SweepSummary:
    """Run ``trials`` on Ray into ``out/<trial.name>/``; return (and write) the summary.

    Args:
        trials: the runs; names must be unique.
        out: the sweep folder.
        address: None for a local Ray, ``"auto"`` or ``"ray://host:10001"`` for a cluster.
        cpus_per_trial: Ray CPUs each trial reserves (and its trainer's BLAS/OpenMP threads).
        num_cpus: CPUs of a local Ray (default: the machine's).
        max_retries: retries of a trial whose worker or trainer is killed.
        log: called with a line per finished trial (None: quiet).
    """
    import ray

    if not trials:
        raise SweepError("trials must not be empty")
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise SweepError(f"trials must have unique names (run folders), got {names}")
    if not cpus_per_trial > 0:
        raise SweepError(f"cpus_per_trial must be > 0, got {cpus_per_trial}")
    if max_retries < 0:
        raise SweepError(f"max_retries must be >= 0, got {max_retries}")
    out = Path(out).resolve()
    threads = str(max(1, int(cpus_per_trial)))
    env = {"OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
    if os.environ.get("PYTHONPATH"):
        env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    started = time.monotonic()
    with ray_session(address, num_cpus):
        # Written once Ray is there: a bad address leaves no folder behind.
        (out / "logs").mkdir(parents=True, exist_ok=True)
        for trial in trials:  # attempts are counted from this mark
            with _log_path(out, trial).open("a") as handle:
                handle.write(SWEEP_MARK)
        # A task runs on one node: wider than every node, Ray waits for it forever.
        widest = max((float(n["Resources"].get("CPU", 0.0)) for n in ray.nodes() if n.get("Alive")),
                     default=0.0)
        if cpus_per_trial > widest:
            raise SweepError(f"cpus_per_trial (--cpus-per-trial): {cpus_per_trial:g} CPUs per "
                             f"trial, but the widest node of this Ray has {widest:g}; no trial "
                             f"could start")
        task = ray.remote(run_trial).options(num_cpus=cpus_per_trial, max_retries=max_retries,
                                             retry_exceptions=[TrialKilled])
        pending = {task.remote(t, str(out), env, os.getcwd()): t for t in trials}
        finished: dict[str, TrialResult] = {}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            trial = pending.pop(ref)
            finished[trial.name] = result = _collect(ray, ref, trial, out)
            if log is not None:
                state = "ok" if result.ok else f"FAILED ({result.error})"
                log(f"  {trial.name}: {state}, {result.episodes_done}/{trial.episodes} episodes, "
                    f"{result.wall_s:.0f} s")
    summary = SweepSummary([finished[n] for n in names], time.monotonic() - started)
    atomic_write_text(out / "sweep.json", json.dumps(summary.to_dict(), indent=1))
    return summary


def _collect(ray, ref, trial: Trial, out: Path) -> TrialResult:
    run_dir = out / trial.name
    attempts = _attempts(out, trial)
    try:
        value = ray.get(ref)
    except (ray.exceptions.RayError, TrialKilled) as err:
        return TrialResult(trial, run_dir, False, _episodes_done(run_dir), attempts, 0.0,
                           f"{type(err).__name__}: {str(err).strip().splitlines()[-1][:300]}")
    done = _episodes_done(run_dir)
    if value["code"] != 0:
        error = f"kgrl train exited with {value['code']}: {value['log_tail'][-500:]}"
    elif done < trial.episodes:  # more is a run trained further before: kgrl train's no-op
        error = f"episodes.csv has {done} rows, expected {trial.episodes}"
    else:
        error = None
    return TrialResult(trial, run_dir, error is None, done, attempts, value["wall_s"], error)


def _attempts(out: Path, trial: Trial) -> int:
    """Attempts of this sweep's last run of the trial, from its log."""
    try:
        log_path = _log_path(out, trial)
        text = log_path.read_text(errors="replace")
    except FileNotFoundError:
        return 0
    last_sweep = text.rsplit(SWEEP_MARK, 1)[-1]
    return last_sweep.count("== attempt on ")
