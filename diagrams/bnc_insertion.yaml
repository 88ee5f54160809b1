# BNC bayonet insertion (paper §IV-B, simulated). Read by kgrl_drake.tasks.bnc.load_scenario
# and turned into a Drake diagram by kgrl_drake.tasks.bnc.build_bnc_diagram.
# Units: metres, seconds, radians unless a key ends in _deg.

plant:
  # 500 Hz plant and controller step. Measured (kgrl_drake.tasks.bnc.run_episode, scripted
  # insertion, arm): 1 ms gave 1.37 simulated s per CPU s in contact, 2 ms gave 2.80, with
  # the same lock, peak force (11.7 vs 10.2 N) and interpenetration (0.10 vs 0.09 mm); jams
  # at 90 N stay stable at 2 ms.
  time_step: 0.002
  # SAP solver. Point contact: measured faster than hydroelastic here (drake-notes: 12.6 vs
  # 6.4 real-time factor on a peg-in-hole), and hydroelastic jammed at 0.1 mm clearance.
  # `lagged` is SAP with Hunt-Crossley dissipation (drake:hunt_crossley_dissipation per
  # geometry). Measured on the scripted insertion: lagged, sap and similar all lock with
  # peak forces 11.7 / 13.6 / 11.7 N and equal speed within noise; see bench_bnc.py.
  discrete_contact_approximation: lagged
  contact_model: point
  # Contact stiffness is set per geometry in models/bnc/*.sdf (1e6 N/m each, 5e5 N/m per
  # pair): 10 N penetrates 0.02 mm, well inside the 0.2 mm radial clearance.

# The models that do not depend on the driver. The builder adds the jack weld (nominal
# pose + the episode's error) and the driver (gantry or arm) with its plug weld.
directives:
  - add_model:
      name: task_board
      file: package://kgrl_drake_models/bnc/task_board.sdf
  - add_weld:
      parent: world
      child: task_board::board_top
      X_PC:
        translation: [0.55, 0.0, 0.10]
  - add_model:
      name: bnc_jack
      file: package://kgrl_drake_models/bnc/bnc_jack.sdf
  - add_model:
      name: bnc_plug
      file: package://kgrl_drake_models/bnc/bnc_plug.sdf

jack:
  parent_frame: task_board::board_top
  child_frame: bnc_jack::jack_base
  nominal_xy: [0.0, 0.0]                 # on the board
  nominal_yaw_deg: 0.0
  mu: 0.3                                # nominal friction of the jack's surfaces

# Per-episode uncertainty (seeded). The robot acts in the NOMINAL target frame.
uncertainty:
  xy_sigma: 0.0007                       # 0.7 mm, per axis
  yaw_sigma_deg: 1.0
  friction_scale: [0.7, 1.3]             # uniform factor on the jack's mu

# Which device carries the plug:
#   gantry: a 6-DoF Cartesian gantry whose joints are [x y z a_z a_y a_x] in the nominal
#           target frame, with SAP's implicit PD actuators = a Cartesian impedance.
#   arm:    the iiwa14 with kgrl_drake.systems.CartesianImpedanceController.
driver: arm

gantry:
  # Joint order [x y z a_z a_y a_x]. The same stiffness as the arm's impedance below, so
  # the gantry is a fast stand-in for the arm world (damping is implicit here: SAP's PD).
  stiffness: [2000.0, 2000.0, 2000.0, 60.0, 60.0, 60.0]   # N/m, N m/rad
  damping: [60.0, 60.0, 60.0, 0.5, 0.5, 0.5]              # N s/m, N m s/rad
  effort_limits: [40.0, 40.0, 40.0, 5.0, 5.0, 5.0]        # N, N m

arm:
  directives:
    - add_model:
        name: iiwa14
        file: package://kgrl_drake_models/iiwa14/iiwa14.sdf
    - add_weld:
        parent: world
        child: iiwa14::iiwa_link_0
    - add_weld:
        parent: iiwa14::iiwa_flange
        child: bnc_plug::plug_mount
  q_nominal: [0.0, 0.5, 0.0, -1.6, 0.0, 1.04, 0.0]
  # Drake's spatial order here: [rot_x rot_y rot_z (N m/rad), trans_x trans_y trans_z (N/m)]
  stiffness: [60.0, 60.0, 60.0, 2000.0, 2000.0, 2000.0]
  damping: [2.0, 2.0, 2.0, 60.0, 60.0, 60.0]
  wrench_cutoff_hz: 30.0
  sensor_period: 0.002                   # wrench sensor and collision monitor update period
  nullspace_stiffness: 10.0
  torque_limits: [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]

lock:
  depth_tol: 0.0005                      # ceiling within 0.5 mm of the jack's top face
  lateral_tol: 0.001
  tilt_tol_deg: 5.0
  angle_tol_deg: 8.0                     # within 8 deg of the slot's closed end
  period: 0.01                           # the latch needs no more than 100 Hz

monitor:
  force_threshold: 30.0                  # N on the plug: counts as a collision (r_T = -50)

episode:
  duration: 7.0
