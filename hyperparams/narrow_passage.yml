# TQC hyperparameters for the 2D narrow-passage study (paper §IV-A), in rl-baselines3-zoo's
# format: keyed by gymnasium id, with n_timesteps (loadable by
# `python -m rl_zoo3.train --algo tqc --env kgrl/NarrowPassage-KGRL-v0 --gym-packages kgrl_drake.envs -conf hyperparams/narrow_passage.yml`).
# The three methods get IDENTICAL settings (the comparison must be honest), through one
# anchor; only the env's action wiring differs. A test checks them against the paper and
# against each other.
#
# From the paper: "learning rate = 0.001, soft update coefficient = 0.02, discount
# factor = 0.99, training frequency = 8, gradient steps = 8, entropy regularization
# coefficient = auto", "a DNN with 2 hidden layers with 256 neurons each".
# Not in the paper (SB3/TQC defaults or sized for 100 episodes x <= 400 steps):
# n_timesteps (100 episodes x 400 steps; `kgrl train --episodes N` counts episodes
# instead), learning_starts (SB3's default), batch_size (TQC's default), buffer_size
# (holds every transition of a 100-episode run, 40k steps, with room to extend), the
# quantile settings (TQC's defaults: 25 quantiles, 2 critics, drop 2 per net).
# Write floats as 1.0e-3 or !!float 1e-3: YAML 1.1 reads a bare "1e-3" as a string.
kgrl/NarrowPassage-KGRL-v0: &narrow_passage
  n_timesteps: !!float 4e4
  policy: MlpPolicy
  learning_rate: 1.0e-3
  tau: 0.02
  gamma: 0.99
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  learning_starts: 100
  batch_size: 256
  buffer_size: 100000
  top_quantiles_to_drop_per_net: 2
  policy_kwargs:
    net_arch: [256, 256]
    n_quantiles: 25
    n_critics: 2
  env_kwargs: {}

kgrl/NarrowPassage-Residual-v0: *narrow_passage
kgrl/NarrowPassage-SafeResidual-v0: *narrow_passage
