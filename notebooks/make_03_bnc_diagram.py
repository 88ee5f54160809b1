"""Generate notebooks/03_bnc_diagram.ipynb (run: .venv/bin/python notebooks/make_03_bnc_diagram.py)."""
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

cells = [
    new_markdown_cell("""# 03 — The BNC world as a Drake diagram

The simulated version of the paper's real-robot task (§IV-B): a torque-controlled iiwa14
with a BNC plug at its flange, a BNC jack with two bayonet lugs on a task board, Cartesian
impedance control, wrench, collision and lock sensing. Insertion needs three stages:
**align**, **push** along the axis, and a **quarter turn** that follows the L-slot to the
locked end.

This notebook builds the diagram piece by piece, draws its system graph, and runs the
scripted insertion."""),
    new_code_cell("""import math
import numpy as np
import matplotlib.pyplot as plt
from kgrl_drake.tasks.bnc import load_scenario, DEFAULT_SCENARIO

scenario = load_scenario()
print(DEFAULT_SCENARIO.name)
print("plant:", scenario.plant_config)
print("driver:", scenario.driver)
print("uncertainty:", scenario.uncertainty)"""),
    new_markdown_cell("""## 1. Plant and scene graph from the model directives

SAP with point contact (see the YAML for the measured reasons). The models are offline:
`models/package.xml` registers `package://kgrl_drake_models/...`."""),
    new_code_cell("""from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from kgrl_drake import resources

builder = DiagramBuilder()
plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
parser = Parser(plant)
parser.package_map().AddPackageXml(str(resources.models_package_xml()))
ProcessModelDirectives(ModelDirectives(directives=scenario.directives + scenario.arm.directives),
                       plant, parser)
for i in range(plant.num_model_instances()):
    from pydrake.multibody.tree import ModelInstanceIndex
    m = ModelInstanceIndex(i)
    print(f"{plant.GetModelInstanceName(m):12s} bodies={len(plant.GetBodyIndices(m))}")
plug = plant.GetBodyByName("plug_body")
print("plug collision pieces (convex sleeve sectors + body):",
      len(plant.GetCollisionGeometriesForBody(plug)))
inspector = scene_graph.model_inspector()
props = inspector.GetProximityProperties(plant.GetCollisionGeometriesForBody(plug)[0])
print("point_contact_stiffness:", props.GetProperty("material", "point_contact_stiffness"), "N/m")"""),
    new_markdown_cell("""## 2. The whole world from the builder

`build_bnc_diagram` adds the jack weld (at its nominal pose; `BncDiagram.apply_jack_error`
moves the jack in a Context by the episode's error), the impedance
controller, the wrench sensor at the plug weld, the collision monitor, the lock monitor,
the plug-pose sensor and the contact statistics. With `policy=None` it exports the
`desired_pose` / `desired_pose_rate` inputs (what a learner drives)."""),
    new_code_cell("""from kgrl_drake.tasks.bnc import build_bnc_diagram, draw_jack_error

error = draw_jack_error(scenario, seed=4)
print("episode 4's jack error:", {k: round(v, 5) for k, v in error.as_dict().items()})
bnc = build_bnc_diagram(scenario)  # the jack at its nominal pose; apply_jack_error moves it
print("X_TnomT (what the robot does not know):", np.round(bnc.X_TnomT(error).translation() * 1e3, 3), "mm")
print("inputs :", [bnc.diagram.get_input_port(i).get_name() for i in range(bnc.diagram.num_input_ports())])
print("outputs:", [bnc.diagram.get_output_port(i).get_name() for i in range(bnc.diagram.num_output_ports())])"""),
    new_markdown_cell("## 3. The system graph"),
    new_code_cell("""import shutil, subprocess
from IPython.display import SVG, display

dot = bnc.diagram.GetGraphvizString(max_depth=1)
if shutil.which("dot"):
    svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout
    display(SVG(svg))
else:
    print("graphviz 'dot' is not installed; the graph source (paste into any graphviz viewer):")
    print(dot[:3000] + ("\\n..." if len(dot) > 3000 else ""))"""),
    new_markdown_cell("""## 4. The scripted insertion

The scripted demonstrator knows the true geometry: align 8 mm above the jack at the
slot-entry twist (−90°), push 0.8 mm past the seat, turn to the slot's closed end."""),
    new_code_cell("""from kgrl_drake.tasks.bnc import run_episode

result = run_episode(scenario, policy="scripted", nominal=True, duration=5.6, log_period=0.01)
for key in ("success", "locked", "lock_time", "max_force", "max_penetration", "collision",
            "sim_time", "wall_time", "real_time_factor"):
    print(f"{key:17s} {result[key]}")
assert result["locked"]"""),
    new_code_cell("""t, p = result["log_times"], result["log_poses"]
fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
for k, name in enumerate("xyz"):
    ax[0].plot(t, p[:, k] * 1e3, label=name)
ax[0].set(xlabel="t [s]", ylabel="position in T [mm]", title="plug position")
ax[0].legend()
ax[1].plot(t, np.degrees(p[:, 3]), label="a_z")
ax[1].plot(t, np.degrees(p[:, 4]), label="a_y")
ax[1].plot(t, np.degrees(p[:, 5]), label="a_x")
ax[1].axvline(result["lock_time"], color="k", ls="--", lw=0.8, label="locked")
ax[1].set(xlabel="t [s]", ylabel="angle [deg]", title="plug orientation")
ax[1].legend()
plt.tight_layout()"""),
    new_markdown_cell("""## 5. Hold: no insertion, no lock

The lock monitor needs both the depth and the quarter turn; it latches in the Context."""),
    new_code_cell("""hold = run_episode(scenario, policy="hold", nominal=True, duration=0.5)
print("hold locked:", hold["locked"], " depth error [mm]:", round(hold["final_lock_status"][0] * 1e3, 2))
assert not hold["locked"]"""),
    new_markdown_cell("""Next: `kgrl sim --task bnc --policy replay --seed S` replays the demonstrations' mean
in the nominal frame — under the jack's pose error it mostly fails (`kgrl bench bnc`),
which is what KGRL fixes."""),
]
nb = new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                         "language": "python"}})
out = Path(__file__).resolve().parent / "03_bnc_diagram.ipynb"
nbformat.write(nb, out)
print(f"wrote {out}")
