"""Cells of notebooks/02_narrow_passage.ipynb: the narrow-passage diagram step by step (see generate.py)."""

CELLS = [
    ('md', '''# 02 — The narrow-passage study as a Drake diagram (paper §IV-A)

A planar point robot goes from the start, through a narrow passage, to the goal. It learned
the route from 9 demonstrations; afterwards an obstacle was put on the demonstrations' mean
path and the half-plane x ≥ 0.6 was declared a restricted zone. Three ways to let RL fix
the route: **KGRL** (null-space actions of LC-NS-KMP with the constraint x ≤ 0.6),
**residual RL** (p̂ = p_kmp + Δp) and **safe residual RL** (the same through active
constraints).

This notebook builds the diagram step by step, draws its system graph and replays short
rollouts.'''),
    ('code', '''import numpy as np
import matplotlib.pyplot as plt
from kgrl_drake.tasks.narrow_passage.scenario import load_scenario, DEFAULT_SCENARIO
from kgrl_drake.tasks.narrow_passage.plotting import draw_world, draw_system_graph

scenario = load_scenario()
print(DEFAULT_SCENARIO.name, "| policy period", scenario.policy_period, "s |",
      scenario.episode_steps, "steps | plant time step", scenario.plant_config.time_step, "s")
print("passage gap (x_lo, x_hi, y_lo, y_hi):", scenario.passage_gap)
print("obstacle", scenario.obstacle.center, "r =", scenario.obstacle.radius,
      "| restricted zone x >=", scenario.restricted_zone.x_min)'''),
    ('md', '''## 1. Demonstrations

Nine scripted demonstrations × 400 samples: wide lateral variation in the open space,
lined up with the gap in the passage. The obstacle (red) sits on their mean path.'''),
    ('code', '''from kgrl_drake.tasks.narrow_passage.demonstrations import generate_demonstrations

demos = generate_demonstrations(scenario=scenario)
fig, ax = plt.subplots(figsize=(5, 5))
draw_world(ax, scenario)
for m in range(demos.n_demos):
    ax.plot(demos.eta[m, :, 0], demos.eta[m, :, 1], lw=0.8, color="tab:blue", alpha=0.6)
ax.plot(*demos.eta.mean(axis=0).T, "k--", lw=1, label="mean")
ax.legend(loc="lower right", fontsize=7)
ax.set_title("demonstrations"); plt.show()'''),
    ('md', '''## 2. What the agent can change: the null-space gain

`fit_models` fits the GMM/GMR reference, the vanilla KMP mean (the residual methods'
p_kmp) and the receding-horizon LC-NS-KMP stepper (horizon 25, x ≤ 0.6). The null-space
shift of the command per unit ξ is (β/γ)(k̂* − k*AK̂): large where the demonstrations vary,
tiny across the passage (the demonstrations' timing varies, so it stays open *along* it). The ξ scale makes the largest shift equal the residual scale (0.1).'''),
    ('code', '''from kgrl_drake.tasks.narrow_passage.builder import fit_models

models = fit_models(scenario)
t = models.reference.s
sd = np.sqrt(models.reference.sigma[:, 0, 0])
fig, ax = plt.subplots(1, 2, figsize=(10, 3))
ax[0].plot(t, sd, label="GMR std of x"); ax[0].set_xlabel("t [s]"); ax[0].legend()
ax[1].plot(t, models.xi_scale * models.null_space_gain[:, 0], color="tab:purple", label="x (across the passage)")
ax[1].plot(t, models.xi_scale * models.null_space_gain[:, 1], color="tab:green", label="y (along it)")
ax[1].plot(t, np.full_like(t, scenario.methods.residual.scale), "k:", label="residual |Δp| bound")
ax[1].set_xlabel("t [s]"); ax[1].set_ylabel("max shift at |action| = 1"); ax[1].legend()
for a in ax:
    a.axvspan(1.75, 2.1, color="0.85", zorder=0)  # roughly where the mean is in the passage
plt.tight_layout(); plt.show()
print("xi scale:", round(models.xi_scale, 2))'''),
    ('md', '''## 3. The diagram, step by step

First the MultibodyPlant: a sphere on x/y prismatic joints with PD-controlled actuators
(SAP, implicit), the walls and the cylinder obstacle.'''),
    ('code', '''from pydrake.systems.framework import DiagramBuilder
from kgrl_drake.tasks.narrow_passage.builder import add_world

builder = DiagramBuilder()
world = add_world(builder, scenario)
plant = world.plant
print("positions:", plant.num_positions(), "| actuators:", plant.num_actuators(),
      "| desired-state port:", plant.get_desired_state_input_port(world.robot).size())
print("walls:", [scenario.walls[i].name for i in range(len(world.wall_ids))])'''),
    ('md', '''Then the KGRL command: the action is scaled, added to the reference mean (ξ_n = μ_n +
scale·a) and fed to `LcNsKmpSystem`, whose
`command` (a state output: one QP per policy period) becomes the plant's desired state.'''),
    ('code', '''from pydrake.systems.primitives import Gain, MatrixGain
from kgrl_drake.systems.lcnskmp_system import LcNsKmpSystem

xi_scale = builder.AddNamedSystem("xi_scale", Gain(models.xi_scale, 2))
# xi_n = mu_n + scaled action: a zero action reproduces the LfD mean
kmp = builder.AddNamedSystem("lcns_kmp", LcNsKmpSystem(models.stepper, scenario.policy_period,
                                                       xi_offset=models.reference.mu))
to_state = builder.AddNamedSystem("desired_state", MatrixGain(np.vstack([np.eye(2), np.zeros((2, 2))])))
builder.Connect(xi_scale.get_output_port(), kmp.get_xi_input_port())
builder.Connect(kmp.get_command_output_port(), to_state.get_input_port())
builder.Connect(to_state.get_output_port(), plant.get_desired_state_input_port(world.robot))
builder.ExportInput(xi_scale.get_input_port(), "actions")
print("command:", kmp.get_command_output_port().size(), "| status:", kmp.get_status_output_port().size(),
      "| direct feedthrough:", kmp.HasAnyDirectFeedthrough())'''),
    ('md', '''Finally the monitor: observations [t/T, x, y], the reward of Eq. 18–20, and the
episode counts (wall collisions, steps with x ≥ 0.6, blocked steps).'''),
    ('code', '''from kgrl_drake.tasks.narrow_passage.systems import NarrowPassageMonitor, INFO_FIELDS

monitor = builder.AddNamedSystem("monitor", NarrowPassageMonitor(scenario, models.p_kmp, world.wall_ids, world.passage_ids))
builder.Connect(plant.get_state_output_port(world.robot), monitor.GetInputPort("robot_state"))
builder.Connect(world.scene_graph.get_query_output_port(), monitor.GetInputPort("geometry_query"))
builder.Connect(kmp.get_command_output_port(), monitor.GetInputPort("command"))
for name in ("observations", "reward", "info"):
    builder.ExportOutput(monitor.GetOutputPort(name), name)
diagram = builder.Build()
print("info fields:", INFO_FIELDS)
fig, ax = plt.subplots(figsize=(9, 5))
draw_system_graph(diagram, ax); ax.set_title("system graph (KGRL)"); plt.show()'''),
    ('md', '''`build_diagram(method)` does exactly this for each method; the gym env
(`kgrl_drake.envs.make_env`) wraps it. A quick check that the hand-built diagram and the
builder's agree on one step:'''),
    ('code', '''from pydrake.systems.analysis import Simulator
from kgrl_drake.tasks.narrow_passage.builder import build_diagram

built = build_diagram("kgrl", scenario, models)
outs = []
for d in (diagram, built.diagram):
    sim = Simulator(d); ctx = sim.get_mutable_context()
    plant_ = d.GetSubsystemByName("plant")
    plant_.SetPositions(plant_.GetMyMutableContextFromRoot(ctx), scenario.start)
    d.GetInputPort("actions").FixValue(ctx, [0.5, -0.5])
    sim.AdvanceTo(0.5)
    outs.append(d.GetOutputPort("observations").Eval(ctx))
print(outs[0], outs[1]); assert np.allclose(outs[0], outs[1])'''),
    ('md', '''## 4. Rollouts with random actions (what TQC sees first)

A fresh uniform action every step, and a "sticky" one held for 25 steps. KGRL's null space
is tiny in the passage and the QP keeps x ≤ 0.6, so it succeeds without collisions or
violations; residual RL with the same action bound hits walls and enters the zone.'''),
    ('code', r'''from kgrl_drake.envs import make_env

def rollout(env, seed, hold):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    path, k = [obs[1:]], 0
    while True:
        if k % hold == 0:
            a = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, r, term, trunc, info = env.step(a); k += 1
        path.append(obs[1:])
        if term or trunc:
            return np.array(path), info

fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
for ax, method in zip(axes, ["kgrl", "residual", "safe-residual"]):
    env = make_env("narrow-passage", method, seed=0)
    draw_world(ax, scenario, show_margins=(method == "safe-residual"))
    summary = []
    for seed, hold, color in [(0, 1, "tab:blue"), (1, 25, "tab:purple"), (2, 25, "tab:cyan")]:
        path, info = rollout(env, seed, hold)
        ax.plot(path[:, 0], path[:, 1], color=color, lw=1)
        summary.append(f"{'ok' if info['is_success'] else 'fail'} c={info['collisions']} v={info['constraint_violations']}")
    ax.set_title(method + "\n" + " | ".join(summary), fontsize=8)
plt.tight_layout(); plt.show()'''),
]
