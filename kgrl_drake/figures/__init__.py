"""Reproductions of the paper's figures (matplotlib, Agg backend, PNG files)."""
