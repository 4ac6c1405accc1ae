import os

# Must precede any mujoco import: the renderer picks its GL backend at import.
os.environ.setdefault("MUJOCO_GL", "egl")

# Hypothesis profiles for the reader fuzz tests (tests/fuzz/, docs/fuzzing.md). CI (CI=true) is
# reproducible: derandomized, no example database. `HYPOTHESIS_PROFILE=long` is the long run.
try:
    from hypothesis import HealthCheck, settings
except ImportError:  # the fuzz tests then fail on their own import, loudly
    pass
else:
    _common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    settings.register_profile("ci", max_examples=250, derandomize=True, database=None, print_blob=True, **_common)
    settings.register_profile("dev", max_examples=250, **_common)
    settings.register_profile("long", max_examples=int(os.environ.get("HYPOTHESIS_LONG_EXAMPLES", "12000")), database=None, print_blob=True, **_common)
    _ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if _ci else "dev"))
