"""The two worlds: ``narrow_passage`` (paper §IV-A) and ``bnc`` (paper §IV-B, simulated).

Each task package has one builder that turns a scenario from ``diagrams/*.yaml`` into a
Drake diagram.
"""
