"""The paper's experiments (docs/model.md section 8.3), the classic Vicsek ones and the
hop hierarchy's, each one call.

``EXPERIMENTS`` maps every name to the function that runs it; every module
of this folder registers its experiments here, and a test checks that each
one runs in its quick variant and writes its three files.
"""

from __future__ import annotations

from collections.abc import Callable

from flocknav.experiments import (
    classic,
    evolution,
    flights,
    hierarchy,
    radius,
    robustness,
    table1,
    three_d,
    weights,
)
from flocknav.experiments.common import Outcome, Settings, write_outcome

EXPERIMENTS: dict[str, Callable[[Settings], Outcome]] = {
    "table1": table1.run,
    "fig3": evolution.run_fig3,
    "fig4": evolution.run_fig4,
    "fig5": weights.run_fig5,
    "fig6": weights.run_fig6,
    "fig7": radius.run_fig7,
    "fig8": radius.run_fig8,
    "fig9": flights.run_fig9,
    "fig10": flights.run_fig10,
    # Beyond the paper: the classic Vicsek results (docs/physics.md).
    "vicsek1995": classic.run_vicsek1995,
    "chate2004": classic.run_chate2004,
    # Beyond the paper: its closing question, deeper hierarchies (docs/model.md 3.1).
    "hierarchy": hierarchy.run_hierarchy,
    # Beyond the paper: real-world conditions (docs/realworld.md).
    "robustness": robustness.run_robustness,
    # Beyond the paper: three dimensions (docs/3d.md).
    "3d-table1": three_d.run_3d_table1,
    "3d-radius": three_d.run_3d_radius,
    "3d-avoid": three_d.run_3d_avoid,
    "3d-kbeta": three_d.run_3d_kbeta,
}


def resolve_names(names: list[str]) -> list[str]:
    """Expand ``all`` and refuse unknown names (in the order given, no repeats)."""
    if not names:
        raise ValueError(f"names: got none, give one or more of {', '.join(EXPERIMENTS)} or all")
    out: list[str] = []
    for name in names:
        if name == "all":
            chosen = list(EXPERIMENTS)
        elif name in EXPERIMENTS:
            chosen = [name]
        else:
            raise ValueError(f"names: got {name!r}, must be one of {', '.join(EXPERIMENTS)} or all")
        out.extend(n for n in chosen if n not in out)
    return out


__all__ = ["EXPERIMENTS", "Outcome", "Settings", "resolve_names", "write_outcome"]
