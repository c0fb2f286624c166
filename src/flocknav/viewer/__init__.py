"""Watch a recorded run in any browser, offline: one self-contained HTML page (docs/viewer.md).

:func:`write_view` turns a recording (a ``.nc`` file written by ``--record``,
or a :class:`~flocknav.trajectory.Trajectory`) into a page with a player:
play, pause, seek, speed, zoom, pan, follow a drone, trails, the box, path
and obstacles, and Deg(k) / phi(k) below with a cursor on the frame. 3D
recordings (a ``z`` variable) get an orbit view. The player is hand-written
JavaScript drawing on a canvas; the page loads nothing from the network.
"""

from flocknav.viewer.frames import LAYER_COLOURING, Frames, picks
from flocknav.viewer.page import (
    SUFFIXES,
    Page,
    PageTooLargeError,
    ViewOptions,
    check_output,
    check_run_page,
    page_size,
    write_view,
)

__all__ = [
    "LAYER_COLOURING",
    "SUFFIXES",
    "Frames",
    "Page",
    "PageTooLargeError",
    "ViewOptions",
    "check_output",
    "check_run_page",
    "page_size",
    "picks",
    "write_view",
]
