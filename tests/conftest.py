"""Shared test settings: headless SDL and matplotlib, a hypothesis profile sized for two cores."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path

from hypothesis import HealthCheck, settings

from irldrive.cpu_threads import limit_xla_threads
from irldrive.jaxcache import enable_compilation_cache

# XLA's older CPU code emitters for the tests: a fresh machine's suite is mostly compilation, and
# these compile its programs about 40% faster (they run about a third slower). The programs are the
# same HLO; their numbers can differ from the command's in the last bits, and no test compares with a
# number the command computed under XLA's defaults, which it keeps (docs/speed.md, "The test suite").
# Set before JAX creates its client (below); the tests' CLI subprocesses and Ray workers inherit it,
# and JAX's compilation cache keys include it.
LEGACY_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
if LEGACY_EMITTERS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {LEGACY_EMITTERS}".strip()

# As the command line: XLA on one core; each xdist worker on its own one (gw0 -> the first, ...).
limit_xla_threads(1, offset=int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0))

# One compilation cache for both xdist workers, the CLI calls and later runs of this checkout.
os.environ.setdefault(
    "IRLDRIVE_JAX_CACHE", str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax")
)
enable_compilation_cache()

settings.register_profile(
    "irldrive", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("irldrive")
