# TQC hyperparameters for the 2D narrow-passage study (paper §IV-A), rl-baselines3-zoo
# style: one section per method, the shared settings in an anchor. The three methods get
# IDENTICAL settings (the comparison must be honest); only the env's action wiring
# differs. A test checks these against the paper and against each other.
#
# From the paper: "learning rate = 0.001, soft update coefficient = 0.02, discount
# factor = 0.99, training frequency = 8, gradient steps = 8, entropy regularization
# coefficient = auto", "a DNN with 2 hidden layers with 256 neurons each".
# Not in the paper (SB3/TQC defaults or sized for 100 episodes x <= 400 steps):
# learning_starts (SB3's default), batch_size (TQC's default), buffer_size (holds
# every transition of a 100-episode run, 40k steps, with room to extend), the quantile
# settings (TQC's defaults: 25 quantiles, 2 critics, drop 2 per net).
# Write floats as 1.0e-3, not 1e-3: YAML 1.1 reads "1e-3"
# as a string (the loader converts such strings back to numbers anyway).
common: &common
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

kgrl: *common
residual: *common
safe-residual: *common
