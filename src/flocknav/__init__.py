"""flocknav: drone swarms flying in formation when only one drone knows the way.

The hierarchical weighting Vicsek model (WVEM) of "Flocking navigation for
drone swarms with a hierarchical weighting Vicsek model" (Drones 2021, 5(3),
74) and its baselines, VEM and VEM-alpha, on a compiled numba core.

>>> import flocknav as fn
>>> params = fn.AlignmentParams.for_model("wvem", agents=201, box=7.0)
>>> params.model, round(params.density, 3)
('wvem', 4.102)

Importing flocknav is cheap: the compiled kernels load on the first run.
"""

from importlib import metadata as _metadata

from flocknav.metrics import consistency_degree, convergence_time, layer_counts, polarisation
from flocknav.neighbours import neighbours
from flocknav.params import (
    BOUNDARIES,
    MODELS,
    PAPER_DENSITY,
    UPDATES,
    AlignmentParams,
    RunParams,
    box_for_density,
)
from flocknav.simulate import (
    Recording,
    Series,
    TrialResult,
    Trials,
    run_trial,
    run_trials,
    summarise,
    trial_seed,
)
from flocknav.state import State, paper_initial_state, wrap_angle

__all__ = [
    "BOUNDARIES",
    "MODELS",
    "PAPER_DENSITY",
    "UPDATES",
    "AlignmentParams",
    "Recording",
    "RunParams",
    "Series",
    "State",
    "TrialResult",
    "Trials",
    "box_for_density",
    "consistency_degree",
    "convergence_time",
    "layer_counts",
    "neighbours",
    "paper_initial_state",
    "polarisation",
    "run_trial",
    "run_trials",
    "summarise",
    "trial_seed",
    "wrap_angle",
]

try:  # the version lives in pyproject.toml only
    __version__ = _metadata.version("flocknav")
except _metadata.PackageNotFoundError:  # run from a source tree that is not installed
    __version__ = "0+unknown"
