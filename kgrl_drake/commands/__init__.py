"""Subcommands of the ``kgrl`` CLI, one module each (see ``kgrl_drake.cli``)."""
