from hypothesis import HealthCheck, settings

# The kernels compile once per session; examples are cheap after that but the
# suite must stay within a few minutes on 2 cores.
settings.register_profile(
    "flocknav",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("flocknav")
