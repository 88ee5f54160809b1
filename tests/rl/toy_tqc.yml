# Small TQC settings for the toy env of the RL tests (fast, not the paper's), in the zoo
# format; a custom task's section is found by its task string, else "default".
default:
  n_timesteps: 4000
  learning_rate: 1.0e-3
  tau: 0.02
  gamma: 0.99
  train_freq: 8
  gradient_steps: 8
  ent_coef: auto
  learning_starts: 20
  batch_size: 32
  buffer_size: 5000
  policy_kwargs:
    net_arch: [32, 32]
    n_quantiles: 5
