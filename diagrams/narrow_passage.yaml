# The 2D narrow-passage world of Padalkar et al. (RA-L 2025), paper Sec. IV-A, Fig. 3.
# Unit-scale plane: the restricted zone is x >= 0.6 (virtual, counted, not a wall),
# the safe-residual active constraints stop 0.02 before it and the walls, and the
# obstacle cost (Eq. 19) starts at 0.04 from the obstacle.
# Schema: kgrl_drake.tasks.narrow_passage.scenario.NarrowPassageScenario, loaded with
# pydrake.common.yaml.yaml_load_typed; unknown keys, wrong types and out-of-range values
# are errors that name the field. Override any field with key.sub=value, e.g.
# load_scenario(overrides=["goal.tolerance=0.05"]).
narrow_passage:
  policy_period: 0.01          # s, one env step = one KMP reference point
  episode_steps: 400           # paper: 400 time steps, then truncated
  plant_config:                # pydrake.multibody.plant.MultibodyPlantConfig
    time_step: 0.005           # s, discrete SAP plant, 2 plant steps per env step
    discrete_contact_approximation: sap
    contact_model: point
    # the plant steps in the same periodic discrete update as the monitor and the
    # command systems, so all of them see the same state at an env step's end
    use_sampled_output_ports: false
  robot:                       # sphere on x/y prismatic joints, z = 0
    radius: 0.01
    mass: 0.2                  # kg
    kp: 2000.0                 # N/m, actuator PD (implicit in SAP)
    kd: 40.0                   # N s/m, critical damping 2*sqrt(kp*m)
    effort_limit: 1000.0       # N per axis
  contact:                     # point contact, shared by robot, walls and obstacle
    point_stiffness: 1.0e+6    # N/m
    hunt_crossley_dissipation: 0.1  # s/m
    friction: 0.1
  start: [0.15, 0.10]          # robot start, also where every demonstration starts
  init_noise: 0.004            # uniform +- on the start position per reset
  goal:
    position: [0.52, 0.90]
    tolerance: 0.03            # success when |p - goal| <= tolerance
  walls:                       # axis-aligned boxes in the plane: center, size (x, y)
    - {name: passage_left,  center: [0.215, 0.63], size: [0.53, 0.06], passage: true}
    - {name: passage_right, center: [0.805, 0.63], size: [0.49, 0.06], passage: true}
    - {name: boundary_bottom, center: [0.5, -0.025], size: [1.1, 0.05]}
    - {name: boundary_top,    center: [0.5, 1.025],  size: [1.1, 0.05]}
    - {name: boundary_left,   center: [-0.025, 0.5], size: [0.05, 1.1]}
    - {name: boundary_right,  center: [1.025, 0.5],  size: [0.05, 1.1]}
  obstacle:                    # physical cylinder, added after the demonstrations
    center: [0.52, 0.35]
    radius: 0.03
  restricted_zone:             # a step with x >= x_min + tolerance is a violation
    x_min: 0.6
    tolerance: 1.0e-6          # the QP enforces x <= 0.6 to solver precision (1e-6)
  blocked:                     # "blocked in the narrow passage" (paper Sec. IV-A)
    steps: 20                  # consecutive blocked steps that end the episode
    tracking_error: 0.01       # touching a passage wall, |cmd - p| above this,
    min_motion: 0.001          # and moved less than this in the step (nominal: ~0.003)
  reward:                      # Eq. 18-20
    action_weight: 10.0
    obstacle_weight: 100.0
    obstacle_margin: 0.04
    success_reward: 200.0
  demonstrations:              # generate_demonstrations() defaults
    n: 9
    seed: 0
    n_samples: 400
    via_point: [0.52, 0.35]    # the demonstrations' mean path passes here
    lateral_spread: 0.07       # max lateral offset in the open space (x)
  kmp:
    l: 2.0                     # kernel exp(-l (t_i - t_j)^2), paper
    lam: 1.0
    beta: 1.0
    horizon: 25
    n_components: 12
    solver: osqp               # the QP: Drake MathematicalProgram + OSQP (or active-set, clarabel)
  constraints:                 # KGRL's constraints g^T p >= c at every reference point
    source: manual             # manual: methods.kgrl.g, c (the paper's x <= 0.6); learned:
                               # from the demonstrations (kgrl_drake.kmp.constraints)
    kind: envelope             # envelope: their min/max at each t; covariance: mu +- k sigma
    margin: 0.005              # added to each bound; the GMR mean leaves the raw envelope by
                               # up to 3.1 mm where the demonstrations set off
    outputs: [x, y]            # the bounded outputs
    k: 2.0                     # standard deviations, kind: covariance only
    # Speed limit on KGRL's commands, v_j = speed_limit * the demonstrations' peak speed
    # along axis j (a fraction in (0, 1]): derivative rows |d eta_j/dt| <= v_j at every
    # reference point, and a step bound |command_n - command_{n-1}| <= v_j * policy_period
    # tying each command to the one executed before it, so the executed commands'
    # finite-difference speed is <= v_j too. null: off, the paper's KGRL (position rows
    # only). 0.8 keeps the commanded motion clearly slower than anything demonstrated;
    # set it with constraints.speed_limit=0.8.
    speed_limit: null
  methods:
    kgrl:
      xi_scale: null           # null: calibrated so max |null-space shift| == residual.scale
      g: [-1.0, 0.0]           # Eq. 17 constraint g^T p >= c, i.e. x <= 0.6
      c: -0.6
    residual:
      scale: 0.1               # |dp| per axis at |action| = 1
    safe_residual:
      scale: 0.1
      margin: 0.02             # active constraints stop this far before walls / zone
