"""Demonstrate the BNC insertion by hand, in the browser: meshcat pose sliders + buttons.

``record_interactively()`` opens the world in meshcat with six sliders for the desired pose
p = [x y z a_z a_y a_x] of the plug in the (nominal) target frame, and three buttons:

* **record** starts a demonstration (the plug's measured pose is sampled from then on),
* **stop** ends it (it is kept only if the connector locked, unless ``keep_unlocked``),
* **finish** writes all kept demonstrations to the output file and returns.

The pieces are usable without a browser (and are tested that way): ``PoseSliderRecorder``
reads the sliders (``desired_pose``), and records samples (``start`` / ``sample`` /
``stop``); ``SliderPoseSource`` is the LeafSystem that feeds the slider pose to the world
and forwards the measured pose to the recorder at ``period``.

The recording buffer is output data (like a log file), not simulation state, so it lives in
the recorder object rather than in the Context.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from kgrl_drake.kmp import Demonstrations
from kgrl_drake.tasks.bnc.policies import POSE_NAMES

# (slider label, min, max, step, scale to SI): millimetres and degrees on screen.
SLIDERS = (("x [mm]", -20.0, 20.0, 0.05, 1e-3), ("y [mm]", -20.0, 20.0, 0.05, 1e-3),
           ("z [mm]", -40.0, 2.0, 0.05, 1e-3), ("a_z [deg]", -120.0, 30.0, 0.5, math.pi / 180),
           ("a_y [deg]", -15.0, 15.0, 0.1, math.pi / 180),
           ("a_x [deg]", -15.0, 15.0, 0.1, math.pi / 180))
BUTTONS = ("record", "stop", "finish")


class PoseSliderRecorder:
    """Meshcat sliders for the desired pose and a recorder of demonstrations."""

    def __init__(self, meshcat, initial_pose=None, *, keep_unlocked: bool = False):
        self.meshcat = meshcat
        self.keep_unlocked = keep_unlocked
        initial = np.zeros(6) if initial_pose is None else np.asarray(initial_pose, dtype=float)
        for (label, lo, hi, step, scale), value in zip(SLIDERS, initial):
            meshcat.AddSlider(label, lo, hi, step, float(np.clip(value / scale, lo, hi)))
        for name in BUTTONS:
            meshcat.AddButton(name)
        self._clicks = {name: 0 for name in BUTTONS}
        self._current: list[tuple[float, np.ndarray]] | None = None
        self.demos: list[tuple[np.ndarray, np.ndarray]] = []

    # -- sliders -------------------------------------------------------------------------
    def desired_pose(self) -> np.ndarray:
        """The sliders' pose [x y z a_z a_y a_x] in metres and radians."""
        return np.array([self.meshcat.GetSliderValue(label) * scale
                         for label, _, _, _, scale in SLIDERS])

    def set_desired_pose(self, pose) -> None:
        for (label, lo, hi, _, scale), v in zip(SLIDERS, np.asarray(pose, dtype=float)):
            self.meshcat.SetSliderValue(label, float(np.clip(v / scale, lo, hi)))

    # -- recording -----------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self._current is not None

    def start(self) -> None:
        self._current = []

    def sample(self, t: float, measured_pose) -> None:
        if self._current is not None:
            if self._current and t <= self._current[-1][0]:
                return
            self._current.append((float(t), np.asarray(measured_pose, dtype=float).copy()))

    def stop(self, locked: bool = True) -> bool:
        """End the demonstration; keep it if it locked (or ``keep_unlocked``) and it has
        at least 2 samples. Returns whether it was kept."""
        samples, self._current = self._current, None
        if not samples or len(samples) < 2 or not (locked or self.keep_unlocked):
            return False
        t = np.array([s[0] for s in samples])
        self.demos.append((t - t[0], np.stack([s[1] for s in samples])))
        return True

    def poll_buttons(self) -> set[str]:
        """Names of the buttons clicked since the last poll."""
        clicked = set()
        for name in BUTTONS:
            n = self.meshcat.GetButtonClicks(name)
            if n > self._clicks[name]:
                clicked.add(name)
                self._clicks[name] = n
        return clicked

    def demonstrations(self, n_samples: int = 400) -> Demonstrations:
        """The kept demonstrations, each resampled to ``n_samples`` over its duration."""
        if not self.demos:
            raise ValueError("demonstrations: none recorded yet (click 'record', move, 'stop')")
        S, ETA = [], []
        for t, p in self.demos:
            s = np.linspace(0.0, t[-1], n_samples)
            S.append(s)
            ETA.append(np.stack([np.interp(s, t, p[:, k]) for k in range(6)], axis=1))
        return Demonstrations(np.stack(S), np.stack(ETA), POSE_NAMES, "t")


class SliderPoseSource(LeafSystem):
    """Outputs the sliders' pose; samples the measured pose into the recorder.

    Input: ``plug_pose`` (6, measured, in T_nom), ``locked`` (1).
    Outputs: ``desired_pose`` (6), ``desired_pose_rate`` (6, zero).
    """

    def __init__(self, recorder: PoseSliderRecorder, period: float = 0.01):
        super().__init__()
        self._recorder = recorder
        self._pose_in = self.DeclareVectorInputPort("plug_pose", 6)
        self._locked_in = self.DeclareVectorInputPort("locked", 1)
        self.DeclareVectorOutputPort("desired_pose", 6, self._calc_pose)
        self.DeclareVectorOutputPort("desired_pose_rate", 6, self._calc_rate)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _calc_pose(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._recorder.desired_pose())

    def _calc_rate(self, context, output: BasicVector) -> None:
        output.SetFromVector(np.zeros(6))

    def _publish(self, context) -> None:
        rec = self._recorder
        clicked = rec.poll_buttons()
        locked = bool(self._locked_in.Eval(context)[0] > 0.5)
        if "stop" in clicked and rec.recording:
            kept = rec.stop(locked)
            print(f"demonstration {'kept' if kept else 'dropped (not locked)'}; "
                  f"{len(rec.demos)} kept", flush=True)
        if "record" in clicked and not rec.recording:
            rec.start()
            print("recording ...", flush=True)
        rec.sample(context.get_time(), self._pose_in.Eval(context))


def record_interactively(out, *, scenario=None, port: int | None = None,
                         n_samples: int = 400, keep_unlocked: bool = False,
                         max_time: float = 3600.0) -> Demonstrations:
    """Open meshcat (prints its URL), let a person demonstrate, write ``out`` on 'finish'.

    This is ``kgrl record-demos``. Runs in real time with the jack at its nominal pose (a
    person demonstrating in the lab). ``port``: meshcat's port (default: the first free
    one from 7000). Meshcat is only touched from this thread: the browser's clicks and
    slider moves arrive over its websocket and are read here each step.
    """
    from pydrake.geometry import Meshcat, MeshcatParams
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from kgrl_drake.tasks.bnc.builder import build_bnc_diagram
    from kgrl_drake.tasks.bnc.scenario import load_scenario

    scenario = load_scenario() if scenario is None else scenario
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost", port=port))
    except RuntimeError as err:
        raise ValueError(f"port: meshcat could not listen on {port}: {err}") from None
    bnc = build_bnc_diagram(scenario, meshcat=meshcat)
    start = bnc.start_pose()
    recorder = PoseSliderRecorder(meshcat, start, keep_unlocked=keep_unlocked)
    builder = DiagramBuilder()
    world = builder.AddSystem(bnc.diagram)
    src = builder.AddSystem(SliderPoseSource(recorder))
    builder.Connect(src.GetOutputPort("desired_pose"), world.GetInputPort("desired_pose"))
    builder.Connect(src.GetOutputPort("desired_pose_rate"), world.GetInputPort("desired_pose_rate"))
    builder.Connect(world.GetOutputPort("plug_pose"), src.GetInputPort("plug_pose"))
    builder.Connect(world.GetOutputPort("locked"), src.GetInputPort("locked"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    bnc.set_initial_pose(sim.get_mutable_context(), start)
    sim.set_target_realtime_rate(1.0)
    sim.Initialize()
    print(f"Open {meshcat.web_url()} : move the sliders; 'record' / 'stop' per demonstration, "
          f"'finish' to write {out}", flush=True)
    while sim.get_context().get_time() < max_time:
        sim.AdvanceTo(sim.get_context().get_time() + 0.1)
        if meshcat.GetButtonClicks("finish") > 0:
            break
    if recorder.recording:
        recorder.stop(bool(world.GetOutputPort("locked").Eval(
            world.GetMyContextFromRoot(sim.get_context()))[0] > 0.5))
    demos = recorder.demonstrations(n_samples)
    demos.save(out)
    print(f"wrote {demos.n_demos} demonstrations to {out}", flush=True)
    return demos
