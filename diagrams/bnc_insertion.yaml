# BNC bayonet insertion (paper §IV-B, simulated). Read by kgrl_drake.tasks.bnc.load_scenario
# and turned into a Drake diagram by kgrl_drake.tasks.bnc.build_bnc_diagram.
# Units: metres, seconds, radians unless a key ends in _deg.
# Everything sits under the top-level key `bnc:` (the schema's child name).

bnc:
  plant_config:
    # 500 Hz plant and controller step. Measured (kgrl_drake.tasks.bnc.run_episode, scripted
    # insertion, arm): 1 ms gave 1.37 simulated s per CPU s in contact, 2 ms gave 2.80, with
    # the same lock, peak force (11.7 vs 10.2 N) and interpenetration (0.10 vs 0.09 mm); jams
    # at 90 N stay stable at 2 ms.
    time_step: 0.002
    # SAP solver. Point contact: measured faster than hydroelastic here (docs/drake-facts.md,
    # "Contact": 12.6 vs 6.4 real-time factor on a peg-in-hole), and hydroelastic jammed at
    # 0.1 mm clearance.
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
    # Translational damping 200 N s/m: about 0.85 of critical at 2000 N/m with the arm's
    # 5-11 kg apparent masses at the plug. Measured (make_bnc_env("kgrl"), uniform random
    # actions every step, which is SB3's warm-up episode; 16 episodes each on two errors):
    # at 120 the plug's measured XY left the box by up to 1.01 mm in free space (a physical
    # violation beyond the 1 mm tracking tolerance, in an episode that then locked): moving
    # across the box while descending, the arm's coupled inertia drags the plug 0.5-1 mm
    # sideways. At 200 the largest excursion was 2.57 mm (0.57 mm past the box). At 60 it
    # had been 1.33 mm with the command flipping between the box's edges every 5 steps.
    # kgrl bench bnc-kgrl (the README's three 8-run sets): largest excursion 2.72 mm (2.97
    # at 120), 0 violations; 1-45 >= 0.9 where the vanilla KMP locks in 12 of 12 runs (11),
    # 11-20 >= 0.9 in 22 of 24 (23); fresh errors 0.85 / 0.80 / 0.65 (0.75 / 0.80 / 0.65).
    damping: [2.0, 2.0, 2.0, 200.0, 200.0, 200.0]
    nullspace_stiffness: 10.0
    torque_limits: [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]
    # Bound of the impedance's spring wrench |K e| per axis, same order (N m, N): the
    # gantry's effort limits. Measured (kgrl bench bnc-kgrl, 8 runs): a 4 N bound along the
    # tool axis cut the physical box violations from 849 to 63 (a plug on the jack's rim is
    # pressed less, so the bayonet turn drags it less far), but it also stopped the KGRL mean
    # of kinematic demonstrations from seating the plug at the nominal pose (6 N too; 8 N
    # seats it) and the agent's late success fell; so the default leaves the tool axis at 40 N.
    wrench_limit: [5.0, 5.0, 5.0, 40.0, 40.0, 40.0]

  lock:
    depth_tol: 0.0005                      # ceiling within 0.5 mm of the jack's top face
    lateral_tol: 0.001
    tilt_tol_deg: 5.0
    angle_tol_deg: 8.0                     # within 8 deg of the slot's closed end
    period: 0.01                           # the latch needs no more than 100 Hz

  # The one collision criterion (r_T = -50 in the env; `collision` in kgrl sim and the
  # benchmarks): an arm link touching the board or jack, the arm's external joint torques
  # (the plant's generalized contact forces, low-pass filtered) above a per-joint threshold
  # (how the paper's torque-controlled robot detects collisions), or the filtered F/T force.
  monitor:
    period: 0.002                          # update period of the wrench sensor and the monitor
    wrench_cutoff_hz: 30.0                 # F/T sensor low-pass
    # The F/T force is low-passed again at force_cutoff_hz before force_threshold, so a
    # *sustained* press counts, not the short seat-drop spikes (null: compared unfiltered).
    # A landing on the jack's rim keeps pressing 14-19 N as the reference goes down, and
    # about 1.2 s later the bayonet turn drags the plug out of the XY box; an insertion
    # presses only briefly. 2 Hz-filtered peaks (max_low_pass_force; env at constant or
    # uniform random actions): insertions 4.7-7.9 N (scripted bench path 5.2-6.9 N over 20
    # seeds, the five recorded demonstrations 5.4-7.0 N whose 30 Hz F/T peaks are 9-18 N,
    # the demo-mean replays that lock 4.8-7.6 N, the KGRL mean 4.7-5.9 N, random
    # exploration 6.6-7.9 N); rim landings 14-19 N at their plateau. 10 N is 1.27x the
    # highest insertion: a rim landing crosses it at policy step 61-64 (3.0-3.2 s), 19-29
    # steps before the first XY-box violation (the excursion is still <= 2.6 mm). Landings
    # that press 10.5-12.5 N on the rim and then slide in now count as collisions.
    force_cutoff_hz: 2.0
    force_threshold: 10.0
    torque_cutoff_hz: 10.0                 # external joint torque low-pass
    # N m per joint: about the torques a 30 N tool force makes at the insertion pose
    # ([16.5, 15.1, 14.0, 14.0, 2.4, 3.7, 0] N m, J^T f), with a 5 N m floor on the wrist. A
    # scripted insertion peaks at 0.24 of these (kgrl sim --task bnc --policy scripted --nominal --json:
    # max_joint_torque_ratio, with the damped arm).
    joint_torque_thresholds: [15.0, 15.0, 12.0, 12.0, 5.0, 5.0, 5.0]

  episode:
    duration: 7.0

  # KGRL on this task (kgrl_drake.envs.bnc, paper §IV-B). Measured with
  # `kgrl bench bnc-kgrl`; the reasons for each value:
  kgrl:
    policy_period: 0.05        # 20 Hz policy over the 500 Hz plant: 113 steps of 5.6 s
    horizon: 10                # h = 10 points = 0.5 s per receding-horizon window
    l: 2.0                     # the paper's kernel exp(-l (s_i - s_j)^2), s in seconds
    # lam << beta: at a = 0 the command is the GMR mean (the null-space term restores what
    # the KMP's zero-mean prior shrinks; with lam = beta = 1 the mean drifted 1-2 mm off
    # the demonstrations before the landing); gamma = lam + beta sets the null space's size.
    lam: 0.05
    beta: 1.0
    n_components: 8            # GMM components (BIC's choice on the 5 demonstrations)
    xy_limit: 0.002            # Eq. 21: |x|, |y| <= 2 mm at every reference point
    # The KMP's output units (m or rad per unit): 1 mm for positions, so (1 mm)^2 of
    # demonstrated covariance weighs like the unit kernel; 0.1 rad for the twist a_z, whose
    # turn varies by ~8 deg between demonstrations; 1 rad for the tilts.
    output_unit: [0.001, 0.001, 0.001, 0.1, 1.0, 1.0]
    # xi_n = mu_n + diag(xi_scale) a, one fixed scale per output in m / rad. The command's
    # reach at |a_j| = 1 then follows the demonstrations' spread (figures/fig4_bnc): x, y
    # 1.56-1.65 mm from the approach's end to the landing (t = 1.6-2.8 s; 2 mm, the box, before),
    # 0.03-0.4 mm once the sleeve is on the jack (t >= 3.6 s); the twist 4-5 deg during the
    # turn, ~0 while inserting. x, y: 15 mm per unit so that the landing's reach covers the
    # jack's pose uncertainty to 2.3 sigma (0.7 mm per axis). Measured (kgrl bench bnc-kgrl,
    # 45 episodes, action_cost 0.3): at 10 mm per unit the reach there was 1.04-1.10 mm and
    # error1003 (-1.55 mm in x) was never locked (0 of 45); at 15 mm it locked from episode 3
    # (30-episode probe); a held-out 1.2 mm error was first locked at episode 7, and two
    # errors the vanilla KMP locks kept 26 and 28 of 30. At 20 mm per unit with
    # action_cost 0.01, exploration broke the errors the vanilla KMP locks (0.36-0.60).
    xi_scale: [0.015, 0.015, 0.002, 0.25, 0.025, 0.025]
    # Speed limit of the reference sent to the impedance controller (m/s, rad/s per axis):
    # above every demonstrated speed (lateral <= 8 mm/s, z <= 20 mm/s, the turn 50 deg/s),
    # so it shapes only exploration: a full-reach jump across the box in one period would
    # reach 80 mm/s, overshoot the box by 1.7 mm and strike the jack at 20-36 N.
    max_speed: [0.02, 0.02, 0.04, 2.0, 2.0, 2.0]
    # The policy's observation q_t = [t / T, pose / pose_scale, wrench / wrench_scale]
    # (paper §IV-B), clipped to +-10: pose [x y z a_z a_y a_x] in m / rad, the F/T wrench
    # [tau_x tau_y tau_z f_x f_y f_z] in N m / N. Each scale is its signal's working
    # range: x, y the 2 mm box; the contact torques 0.1 N m and the lateral forces 2 N (a
    # rim landing's 0.02-0.09 N m and 0.2-1 N, which say on which side the jack is); the
    # axial force 10 N (the collision threshold). Measured with the arm's damping at 120
    # N s/m (kgrl bench bnc-kgrl --fresh-errors --runs 3 --episodes 100): with x, y / 10
    # mm, torques / 1 N m and forces / 10 N the side signals sat at 0.01-0.1 and episodes
    # 81-100 locked 0.65 / 0.60 / 0.50; with these, 0.75 / 0.80 / 0.65. Over episodes
    # 41-100, errors up to 0.5 mm lock 0.89-1.00 (were 0.79-0.93) and 0.5-1 mm 0.66-0.86
    # (0.52-0.79); above 1 mm still 0.25-0.36. Fixed errors (--runs 8, the README's three
    # sets, 24 runs): success over episodes 11-20 >= 0.9 in 23 runs (21 before; error1003
    # fell from 1.0 to 0.8), 36-45 1.0 in 24 (23).
    pose_scale: [0.002, 0.002, 0.01, 1.5707963267948966, 1.5707963267948966, 1.5707963267948966]
    wrench_scale: [0.1, 0.1, 0.1, 2.0, 2.0, 10.0]
    solver: osqp               # Drake MathematicalProgram + OSQP; or active-set, clarabel
    settle_time: 1.0           # s after the reference's end before the time limit
    # m: a measured plug XY beyond xy_limit + 1 mm is a physical violation (with the arm's
    # damping above, uniform random actions, the worst command exploration sends, took the
    # plug at most 0.57 mm past the box in 32 episodes, and training 0.72 mm in 24 runs).
    tracking_tolerance: 0.001
    # Eq. 22's weights, r_a = -action_cost a^T a (on the normalised action, see
    # kgrl_drake.tasks.bnc.reward) and r_f = -force_cost f^T f (the paper's 0.01).
    # action_cost 0.3, not 0.01: with 0.01 the policy's mean swung between episodes (per-episode
    # mean actions up to +-0.9 on every axis while the untrained critic's gradients steered
    # it: Adam moves the actor at its own pace whatever the gradient's size), and exploration
    # broke errors the vanilla KMP locks (kgrl bench bnc-kgrl: error1002 locked 0 of episodes
    # 7-14). 0.3 anchors the mean at the demonstrations' unless an offset pays: a typical fix
    # (|a| ~ 0.4 on two axes) costs ~0.1 per step, a fifth of the lock's +60 over an episode.
    # Measured on 8 held-out errors (25-episode probes, one seed each, x/y xi_scale 10 mm):
    # at 0.3 the two vanilla-locking errors that 0.01 and 0.1 broke locked 25/25, and the
    # four failing errors were first locked at episodes 5, 5, 8 and 14; at 0.6 an error of
    # 1.2 mm was never learned in 25 episodes.
    action_cost: 0.3
    force_cost: 0.01
    demonstrations: {n: 5, seed: 0, samples: 400}
    constraints:               # the LC-NS-KMP constraints g^T p >= c at every point
      source: manual           # manual: the Eq. 21 box above; learned: from the
                               # demonstrations (kgrl_drake.kmp.constraints)
      kind: envelope           # envelope: their min/max at each t; covariance: mu +- k sigma
      margin: 2.5e-4           # m (rad) added to each bound; the GMR mean leaves the raw
                               # XY envelope by up to 0.21 mm (learned_xy_box: mean_margin_mm)
      outputs: [x, y]          # the bounded pose outputs
      k: 2.0                   # standard deviations, kind: covariance only
