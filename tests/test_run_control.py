"""One run control (RunParams) for alignment trials and flights: steps, stop rule, recording."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flocknav as fn
from flocknav.metrics import consistency_degree, polarisation
from flocknav.navigation import FlockingParams, Scenario, run_flight, run_flights
from flocknav.scenarios import ConstantHeading


def _heading_scenario(steps: int) -> Scenario:
    return Scenario(path=ConstantHeading(0.3), laps=0, max_steps=steps, start_heading=0.0)


def _first_settled(deg: np.ndarray, threshold: float, patience: int) -> int | None:
    """The first step of the first run of ``patience`` steps with Deg >= threshold (plain loop)."""
    streak = 0
    for k, d in enumerate(deg):
        streak = streak + 1 if d >= threshold else 0
        if streak == patience:
            return k - patience + 1
    return None


def test_a_flight_records_deg_and_phi_like_the_numpy_measures() -> None:
    params = FlockingParams(agents=12, noise=0.2)
    run = fn.RunParams(threshold=None, max_steps=40, record_series=True, record_every=1)
    r = run_flight(params, _heading_scenario(40), seed=2, run=run)
    assert r.steps == 40  # no threshold: the whole run
    assert r.recording is not None and r.series.consistency is not None
    assert r.series.polarisation is not None
    knows = np.arange(params.agents) < params.informed
    for k in range(r.steps + 1):
        theta = r.recording.headings[k]
        assert r.series.consistency[k] == pytest.approx(
            consistency_degree(theta, 0.3, alpha=knows), abs=1e-12
        )
        assert r.series.polarisation[k] == pytest.approx(polarisation(theta), abs=1e-12)


def test_a_flight_stops_once_its_headings_stay_consistent() -> None:
    params = FlockingParams(agents=10, noise=0.0)
    threshold, patience = 0.99, 5
    full = run_flight(
        params, _heading_scenario(300), seed=1,
        run=fn.RunParams(threshold=None, max_steps=300, record_series=True),
    )  # fmt: skip
    assert full.series.consistency is not None
    k_first = _first_settled(full.series.consistency, threshold, patience)
    assert k_first is not None and k_first + patience - 1 < 300  # the case is not vacuous
    stopped = run_flight(
        params, _heading_scenario(300), seed=1,
        run=fn.RunParams(threshold=threshold, patience=patience, max_steps=300),
    )  # fmt: skip
    assert stopped.steps == k_first + patience - 1
    # The stop changes nothing before it: the same state as the full run at that step.
    again = run_flight(
        params, _heading_scenario(stopped.steps), seed=1,
        run=fn.RunParams(threshold=None, max_steps=stopped.steps),
    )  # fmt: skip
    np.testing.assert_array_equal(stopped.positions, again.positions)


def test_the_run_control_sets_a_flights_length_over_the_scenarios() -> None:
    params = FlockingParams(agents=8)
    r = run_flight(params, _heading_scenario(500), run=fn.RunParams(threshold=None, max_steps=7))
    assert r.steps == 7
    assert len(r.series.cross_track) == 8
    flights = run_flights(
        params, _heading_scenario(500), trials=2, run=fn.RunParams(threshold=None, max_steps=3)
    )
    assert [f.steps for f in flights.results] == [3, 3]


def test_record_every_and_run_together_are_refused() -> None:
    with pytest.raises(ValueError, match=r"^record_every: got 2 as well as run"):
        run_flight(FlockingParams(agents=4), run=fn.RunParams(max_steps=3), record_every=2)
    with pytest.raises(ValueError, match=r"^run: got 3, must be a RunParams"):
        run_flight(FlockingParams(agents=4), run=3)  # type: ignore[arg-type]


def test_an_alignment_trial_without_threshold_runs_every_step() -> None:
    params = fn.AlignmentParams(agents=30, box=2.7)
    r = fn.run_trial(params, fn.RunParams(threshold=None, max_steps=25), seed=3)
    assert r.steps == 25 and r.k_con is None and not r.converged
    # ... to the same state as a trial whose threshold is never met.
    never = fn.run_trial(params, fn.RunParams(patience=10**6, max_steps=25), seed=3)
    np.testing.assert_array_equal(r.final.positions, never.final.positions)
    summary = fn.run_trials(params, fn.RunParams(threshold=None, max_steps=5), trials=2).summary()
    assert math.isnan(summary["reached_reference"])


@pytest.mark.parametrize("threshold", [0.0, 1.0, math.nan, -0.5])
def test_a_threshold_outside_0_1_is_refused(threshold: float) -> None:
    with pytest.raises(ValueError, match=r"^threshold: got"):
        fn.RunParams(threshold=threshold)
