"""Training, evaluation and plotting on top of the ``kgrl_drake`` gym envs (paper §IV).

Modules (import the one you need; this package imports nothing heavy by itself):

- :mod:`kgrl_drake.rl.config`: hyperparameters in rl-baselines3-zoo's format (keyed by
  gym id, with ``n_timesteps``), the resolved run config and ``config.yaml``.
- :mod:`kgrl_drake.rl.algos`: the ``ALGOS`` table (name → algorithm class).
- :mod:`kgrl_drake.rl.envs`: gym id / task / custom task → env, and the wrapper that
  makes resets resumable.
- :mod:`kgrl_drake.rl.episodes`: the per-episode table (``episodes.csv``) from the env's
  declared ``episode_columns``.
- :mod:`kgrl_drake.rl.checkpoint`: verified checkpoints at episode boundaries.
- :mod:`kgrl_drake.rl.callbacks`: the SB3 callback that writes rows, checkpoints and
  stops ``learn()`` after the last episode, and the exact resume.
- :mod:`kgrl_drake.rl.train`: :func:`~kgrl_drake.rl.train.train`, resumable training on
  SB3's ``learn()``.
- :mod:`kgrl_drake.rl.evaluate`: :func:`~kgrl_drake.rl.evaluate.evaluate`.
- :mod:`kgrl_drake.rl.plot`: :func:`~kgrl_drake.rl.plot.plot_runs`, Fig. 5/6-style plots.
"""
