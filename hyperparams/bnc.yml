# TQC hyperparameters for KGRL on the BNC insertion (paper §IV-B), in rl-baselines3-zoo's
# format: keyed by gymnasium id, with n_timesteps. The BNC env implements KGRL only, so
# this is its one section.
# From the paper: "learning rate = 0.001, soft update coefficient = 0.01, discount
# factor = 0.995, training frequency = 8, gradient steps = 8, entropy regularization
# coefficient = auto with initial value of 0.1", 2 hidden layers of 256.
# Not in the paper: n_timesteps (the paper's 45 episodes x 160 policy steps: 7 s at
# 20 Hz plus 1 s of settling), learning_starts, batch_size, buffer_size (SB3/TQC
# defaults, the buffer sized for a few hundred episodes), the quantile settings (TQC
# defaults), and n_steps.
# n_steps: 10-step returns (SB3's NStepReplayBuffer) instead of 1-step TD targets. The lock's
# +60 and a collision's -50 come 40-70 policy steps after the landing that decides them; with
# 1-step targets they reach the landing's Q-values only through ~50 chained bootstraps, and
# TQC did not converge in 45 episodes (kgrl bench bnc-kgrl, 8 runs: success over episodes
# 36-45 of 0.0-1.0, and exploration kept breaking errors the vanilla KMP locks). With 10-step
# returns (the same errors and seeds, the paper's other settings unchanged), measured in the
# README's BNC section.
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
  n_steps: 10
  policy_kwargs:
    net_arch: [256, 256]
    n_quantiles: 25
    n_critics: 2
  env_kwargs: {}
