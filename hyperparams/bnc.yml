# TQC hyperparameters for the BNC insertion (paper §IV-B), rl-baselines3-zoo style.
# From the paper: "learning rate = 0.001, soft update coefficient = 0.01, discount
# factor = 0.995, training frequency = 8, gradient steps = 8, entropy regularization
# coefficient = auto with initial value of 0.1", 2 hidden layers of 256.
# Not in the paper: learning_starts, batch_size, buffer_size (SB3/TQC defaults, the
# buffer sized for a few hundred episodes), the quantile settings (TQC defaults).
common: &common
  policy: MlpPolicy
  learning_rate: 1.0e-3
  tau: 0.01
  gamma: 0.995
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto_0.1
  learning_starts: 100
  batch_size: 256
  buffer_size: 200000
  top_quantiles_to_drop_per_net: 2
  policy_kwargs:
    net_arch: [256, 256]
    n_quantiles: 25
    n_critics: 2
  env_kwargs: {}

kgrl: *common
residual: *common
safe-residual: *common
