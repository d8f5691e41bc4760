import os

from hypothesis import HealthCheck, settings

# Seeded, bounded property tests: the same examples on every run and in CI.
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=200,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
