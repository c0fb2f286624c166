"""Drive a swarm one step at a time: ``initial`` and ``step``, as pure functions.

In the style of Gymnasium's functional environments: the parameters, the
state and a numpy ``Generator`` go in, a new state comes out, nothing is
kept in between. A notebook, a controller or another simulator can then
change the state between steps (move a drone, switch an alpha flag, turn
the reference), and every run can start from any state.

Alignment (an :class:`~flocknav.AlignmentParams`) steps a
:class:`~flocknav.State`; a flight (a
:class:`~flocknav.navigation.FlockingParams` with a
:class:`~flocknav.navigation.Scenario`, by default the paper's navigation
lap) steps a :class:`~flocknav.navigation.FlightState`. ``step`` draws the
step's noise from ``rng`` exactly as a whole run does (one uniform per
drone and step, in label order, none when eta = 0), so stepping from
``initial(params, rng)`` with ``rng = numpy.random.default_rng(trial_seed(s, i))``
follows trial i of seed s (to 1e-12: each call sorts the drones afresh, so
sums may be taken in another order). A flight's laps are not counted: the
path is flown for as long as one steps.

>>> import numpy as np
>>> from flocknav import AlignmentParams, step
>>> params = AlignmentParams(agents=30, box=2.7)
>>> rng = np.random.default_rng(0)
>>> state = step.initial(params, rng)
>>> for _ in range(5):
...     state = step.step(params, state, rng)
>>> state.positions.shape
(30, 2)
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, cast, overload

import numpy as np

from flocknav.params import AlignmentParams, RunParams
from flocknav.state import State

if TYPE_CHECKING:
    from flocknav.navigation import FlightState, FlockingParams, Scenario

# One update and no stopping: no threshold.
_ONE_STEP = RunParams(threshold=None, max_steps=1)


@overload
def initial(params: AlignmentParams, rng: np.random.Generator) -> State: ...


@overload
def initial(
    params: FlockingParams, rng: np.random.Generator, scenario: Scenario | None = None
) -> FlightState: ...


def initial(
    params: AlignmentParams | FlockingParams,
    rng: np.random.Generator,
    scenario: Scenario | None = None,
) -> State | FlightState:
    """The state at step 0, drawn from ``rng``: the paper's initial condition
    for alignment (:func:`~flocknav.paper_initial_state`), the scenario's start
    for a flight (:func:`~flocknav.navigation.initial_flock`)."""
    if isinstance(params, AlignmentParams):
        from flocknav.state import paper_initial_state

        return paper_initial_state(params, rng)
    from flocknav.navigation import navigation_scenario, start_state

    return start_state(params, navigation_scenario() if scenario is None else scenario, rng)


@overload
def step(params: AlignmentParams, state: State, rng: np.random.Generator) -> State: ...


@overload
def step(
    params: FlockingParams,
    state: FlightState,
    rng: np.random.Generator,
    scenario: Scenario | None = None,
) -> FlightState: ...


def step(
    params: AlignmentParams | FlockingParams,
    state: State | FlightState,
    rng: np.random.Generator,
    scenario: Scenario | None = None,
) -> State | FlightState:
    """The state one step after ``state`` (eq. 11-12 and the move; for a
    flight, eq. 13-19), with the step's noise drawn from ``rng``."""
    if isinstance(params, AlignmentParams):
        from flocknav.simulate import advance, check_state

        alignment = cast(State, state)
        check_state(params, alignment)  # (it refuses a FlightState)
        return cast(State, advance(params, _ONE_STEP, alignment, rng)[0])
    from flocknav.navigation import FlightState, check_flight_state, fly, navigation_scenario

    flight = cast(FlightState, state)
    check_flight_state(params, flight)  # (it refuses a State)
    scenario = navigation_scenario() if scenario is None else scenario
    return cast(FlightState, fly(params, replace(scenario, laps=0), flight, rng, _ONE_STEP)[0])
