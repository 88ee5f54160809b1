"""Suite-wide settings: headless plotting and a hypothesis profile that fits CI's budget."""
import os

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import HealthCheck, settings  # noqa: E402

# Drake solves take milliseconds; the default 200 ms deadline flakes on a loaded 2-core box.
settings.register_profile("ci", deadline=None, max_examples=25,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
