"""Training, evaluation and plotting on top of the ``kgrl_drake`` gym envs (paper §IV).

Modules (import the one you need; this package imports nothing heavy by itself):

- :mod:`kgrl_drake.rl.config`: TQC hyperparameters from YAML (rl-baselines3-zoo style),
  ``--set key=value`` overrides, validation, the resolved run config.
- :mod:`kgrl_drake.rl.envs`: task name → gymnasium env (``kgrl_drake.envs.make_env`` or
  a ``module:factory`` spec), and the wrapper that makes resets resumable.
- :mod:`kgrl_drake.rl.episodes`: the per-episode table (``episodes.csv``), written
  atomically.
- :mod:`kgrl_drake.rl.checkpoint`: checkpoints at episode boundaries (model, replay
  buffer, RNG states, episode counter).
- :mod:`kgrl_drake.rl.train`: :func:`~kgrl_drake.rl.train.train`, resumable TQC training.
- :mod:`kgrl_drake.rl.evaluate`: :func:`~kgrl_drake.rl.evaluate.evaluate`.
- :mod:`kgrl_drake.rl.plot`: :func:`~kgrl_drake.rl.plot.plot_runs`, Fig. 5/6-style plots.
"""
