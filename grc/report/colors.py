"""One fixed, colour-blind-safe colour per controller in every figure and table.

Okabe-Ito colours: open loop blue, GRC zero-step bluish green, GRC one-step reddish
purple (the paper's blue, green, magenta), the others orange, vermillion, sky blue,
black, yellow. Chosen by a controller's ``kind`` and ``lookahead``, not its name.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from grc.report.metrics import _int_or_none

OKABE_ITO = {
    "blue": "#0072B2", "bluish green": "#009E73", "reddish purple": "#CC79A7",
    "orange": "#E69F00", "vermillion": "#D55E00", "sky blue": "#56B4E9",
    "black": "#000000", "yellow": "#F0E442",
}
_ROLE_COLORS = (  # (kind, lookahead) -> colour, for the paper's three controllers
    (("open_loop", None), OKABE_ITO["blue"]),
    (("grc", 0), OKABE_ITO["bluish green"]),
    (("grc", 1), OKABE_ITO["reddish purple"]),
)
_OTHER_COLORS = tuple(OKABE_ITO[k] for k in ("orange", "vermillion", "sky blue", "black", "yellow"))



def controller_colors(controllers: Iterable[tuple[str, str | None, Any]]) -> dict[str, str]:
    """A fixed colour per controller, the same in every figure.

    Parameters
    ----------
    controllers : iterable of (name, kind, lookahead)
        In display order. The first open-loop controller is blue, the first plain GRC
        with zero-step lookahead bluish green, the first with one-step lookahead
        reddish purple; the others take orange, vermillion, sky blue, black, yellow,
        then repeat.

    >>> controller_colors([("ol", "open_loop", None), ("z", "grc", 0), ("d", "grc_damped", 0)])
    {'ol': '#0072B2', 'z': '#009E73', 'd': '#E69F00'}
    """
    colors: dict[str, str] = {}
    taken: set[str] = set()
    rest = []
    controllers = list(controllers)
    for name, kind, lookahead in controllers:
        la = _int_or_none(lookahead)
        color = next((c for (k, l), c in _ROLE_COLORS if k == kind and l == la and c not in taken), None)
        if color is None:
            rest.append(name)
        else:
            colors[name] = color
            taken.add(color)
    for i, name in enumerate(rest):
        colors[name] = _OTHER_COLORS[i % len(_OTHER_COLORS)]
    return {n: colors[n] for n, _, _ in controllers}




def experiment_colors(exp: Any) -> dict[str, str]:
    """``controller_colors`` for an experiment's controllers, in its order.

    Parameters
    ----------
    exp : Experiment
    """
    first = exp.runs.drop_duplicates("controller").set_index("controller")
    return controller_colors([(c, first.at[c, "kind"], first.at[c, "lookahead"]) for c in exp.order])

