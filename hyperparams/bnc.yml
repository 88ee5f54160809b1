# TQC hyperparameters for KGRL on the BNC insertion (paper §IV-B), in rl-baselines3-zoo's
# format: keyed by gymnasium id, with n_timesteps. The BNC env implements KGRL only, so
# this is its one section.
# From the paper: "learning rate = 0.001, soft update coefficient = 0.01, discount
# factor = 0.995, training frequency = 8, gradient steps = 8, entropy regularization
# coefficient = auto with initial value of 0.1", 2 hidden layers of 256.
# Not in the paper: n_timesteps (the paper's 45 episodes x 160 policy steps: 7 s at
# 20 Hz plus 1 s of settling), learning_starts, batch_size, buffer_size (SB3/TQC
# defaults, the buffer sized for a few hundred episodes), the quantile settings (TQC
# defaults).
kgrl/Bnc-KGRL-v0:
  n_timesteps: 7200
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
