"""Paired bootstrap intervals and the paper's four claims, from ``metrics.run_metrics``.

**Pairing.** Runs with the same index ``run`` share their seed across controllers
(common random numbers: the seed of run r depends on the base seed and r only), so two
controllers are compared on the runs both completed, pair by pair.

**Intervals.** 95 % percentile bootstrap intervals (``BOOTSTRAP``: 10,000 resamples,
``numpy.random.Generator`` seeded with 0, so a report is reproducible): resample the
run indices with replacement, recompute the statistic on each resample, and take the
2.5 and 97.5 percentiles. The statistics:

- *mean* of one controller's values (total cost, cost per passage): unpaired, over its
  complete runs (passage: runs that executed the passage's last state);
- *ratio of means* ``mean(a) / mean(b)`` over pairs (a controller against open loop:
  resample the shared run indices, ratio of the resampled means);
- *mean difference* ``mean(a - b)`` over pairs (oscillation, passage reductions).

Fewer than 2 values (or pairs) give no interval (NaN); its verdict is inconclusive.

**Controllers by role**, found from the logged meta's ``kind`` and ``lookahead``
(never by name; the first in display order wins): *open loop* ``kind == open_loop``;
*zero-step* ``kind == grc, lookahead == 0``; *one-step* ``kind == grc,
lookahead == 1``; *damped* ``kind == grc_damped``, compared with the plain ``grc``
of the same lookahead (*undamped*).

**Verdict of one part** (a statistic with a claimed direction against a null value:
1 for ratios, 0 for differences): **holds** if the 95 % interval lies entirely on the
claimed side of the null value; **does not hold** if it lies entirely on the other
side; **inconclusive** if it contains the null value, or there is no interval (fewer
than 2 pairs, or a role's controller is absent). **Verdict of a claim**: holds if
every part holds; does not hold if any part does not hold; otherwise inconclusive.

**The claims** (the paper, section IV):

1. *Both GRC modes cut cost vs open loop*: (a) zero-step / open-loop ratio of mean total
   cost < 1; (b) one-step / open-loop < 1.
2. *One-step cuts more than zero-step, most in passage 3*: (a) one-step / zero-step
   ratio of mean total cost < 1; (b) the reduction ``zero - one`` (mm², paired mean) in
   passage 3 exceeds the largest reduction in any other passage: the statistic is
   ``red[3] - max_{p != 3} red[p]`` on each resample, claimed > 0. "Passage 3" is the
   plan's passage named ``passage 3``, else its third passage; none: inconclusive.
3. *One-step oscillates less than zero-step, commanded and executed*: the paired mean
   difference ``one - zero`` of the whole-path oscillation (mm, total variation of the
   lateral offset), (a) of the commanded pose, (b) of the executed pose, claimed < 0.
4. *Damping cuts oscillation at some cost*: (a) ``damped - undamped`` commanded path
   oscillation < 0; (b) ``damped / undamped`` ratio of mean total cost > 1.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from grc.report.metrics import _int_or_none

if TYPE_CHECKING:
    import pandas as pd

HOLDS, FAILS, INCONCLUSIVE = "holds", "does not hold", "inconclusive"


@dataclass(frozen=True)
class Bootstrap:
    """Bootstrap settings: ``resamples``, confidence ``level`` (0.95 = 95 %), ``seed``
    of the ``numpy.random.Generator``."""

    resamples: int = 10_000
    level: float = 0.95
    seed: int = 0

    @property
    def label(self) -> str:
        """How the intervals were made, for table headers."""
        return (f"{self.level:.0%} percentile bootstrap intervals, {self.resamples:,} resamples of the run "
                f"indices (numpy Generator, seed {self.seed})")


BOOTSTRAP = Bootstrap()


@dataclass(frozen=True)
class Interval:
    """A statistic with its bootstrap interval: ``estimate`` (on the data), ``low``,
    ``high`` (NaN: no interval), ``n`` values or pairs it rests on."""

    estimate: float
    low: float
    high: float
    n: int

    def verdict(self, side: str, null: float) -> str:
        """``holds`` / ``does not hold`` / ``inconclusive`` for the claim that the
        statistic is on ``side`` ("<" or ">") of ``null`` (module docstring).

        Parameters
        ----------
        side : {"<", ">"}
        null : float
            1 for ratios, 0 for differences.

        >>> Interval(0.5, 0.4, 0.6, 5).verdict("<", 1.0), Interval(1.2, 1.1, 1.3, 5).verdict("<", 1.0)
        ('holds', 'does not hold')
        >>> Interval(0.9, 0.7, 1.1, 5).verdict("<", 1.0), Interval(0.5, np.nan, np.nan, 1).verdict("<", 1.0)
        ('inconclusive', 'inconclusive')
        """
        if not (np.isfinite(self.low) and np.isfinite(self.high)):
            return INCONCLUSIVE
        below, above = self.high < null, self.low > null
        if side == "<":
            return HOLDS if below else FAILS if above else INCONCLUSIVE
        return HOLDS if above else FAILS if below else INCONCLUSIVE


def bootstrap(columns: Sequence[np.ndarray], statistic: Callable[..., np.ndarray],
              settings: Bootstrap = BOOTSTRAP) -> Interval:
    """Percentile bootstrap of ``statistic`` over rows resampled jointly from ``columns``.

    Parameters
    ----------
    columns : sequence of 1-D arrays of one length n
        Aligned values (pairs: one column per controller, one row per run index).
    statistic : callable
        ``statistic(*resampled)`` where each resampled column has shape ``(B, n)``;
        returns shape ``(B,)``. Called once with shape ``(1, n)`` for the estimate.
    settings : Bootstrap

    >>> iv = bootstrap([np.arange(10.0)], lambda a: a.mean(axis=1))
    >>> iv.estimate, iv.n, bool(iv.low < 4.5 < iv.high)
    (4.5, 10, True)
    """
    cols = [np.asarray(c, dtype=float) for c in columns]
    n = len(cols[0]) if cols else 0
    if n == 0:
        return Interval(np.nan, np.nan, np.nan, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        estimate = float(statistic(*(c[None, :] for c in cols))[0])
        if n < 2:
            return Interval(estimate, np.nan, np.nan, n)
        rng = np.random.default_rng(settings.seed)
        idx = rng.integers(0, n, size=(settings.resamples, n))
        values = np.asarray(statistic(*(c[idx] for c in cols)), dtype=float)
    values = values[np.isfinite(values)]
    if not len(values):
        return Interval(estimate, np.nan, np.nan, n)
    tail = (1.0 - settings.level) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return Interval(estimate, float(low), float(high), n)


def _mean(a: np.ndarray) -> np.ndarray:
    return a.mean(axis=1)


def mean_interval(values: Any, settings: Bootstrap = BOOTSTRAP) -> Interval:
    """Bootstrap interval of the mean of ``values`` (NaN dropped).

    Parameters
    ----------
    values : array_like
    settings : Bootstrap
    """
    v = np.asarray(values, dtype=float)
    return bootstrap([v[np.isfinite(v)]], _mean, settings)


def pairs(metrics: "pd.DataFrame", column: str, a: str, b: str) -> tuple[np.ndarray, np.ndarray]:
    """Values of ``column`` for controllers ``a`` and ``b``, aligned by run index, on
    the runs where both are finite.

    Parameters
    ----------
    metrics : DataFrame
        ``metrics.run_metrics`` output.
    column : str
    a, b : str
        Controller names.
    """
    if column not in metrics:
        return np.zeros(0), np.zeros(0)
    wide = metrics[metrics["controller"].isin([a, b])].pivot_table(
        index="run", columns="controller", values=column, aggfunc="first")
    if a not in wide or b not in wide:
        return np.zeros(0), np.zeros(0)
    if a == b:
        same = wide[a].astype(float).dropna().to_numpy(float)
        return same, same
    both = wide[[a, b]].astype(float).dropna()
    return both[a].to_numpy(float), both[b].to_numpy(float)


def ratio_interval(metrics: "pd.DataFrame", column: str, a: str, b: str,
                   settings: Bootstrap = BOOTSTRAP) -> Interval:
    """Paired ratio of means ``mean(a) / mean(b)`` of ``column`` with its interval.

    Parameters
    ----------
    metrics : DataFrame
        ``run_metrics`` output.
    column : str
        E.g. ``total_cost`` or ``cost_mm2[passage 3]``.
    a, b : str
        Numerator and denominator controllers.
    settings : Bootstrap
    """
    x, y = pairs(metrics, column, a, b)
    return bootstrap([x, y], lambda p, q: p.mean(axis=1) / q.mean(axis=1), settings)


def difference_interval(metrics: "pd.DataFrame", column: str, a: str, b: str,
                        settings: Bootstrap = BOOTSTRAP) -> Interval:
    """Paired mean difference ``mean(a - b)`` of ``column`` with its interval.

    Parameters
    ----------
    metrics : DataFrame
        ``run_metrics`` output.
    column : str
    a, b : str
        Controllers.
    settings : Bootstrap
    """
    x, y = pairs(metrics, column, a, b)
    return bootstrap([x - y], _mean, settings)


def roles(runs: "pd.DataFrame", order: Sequence[str]) -> dict[str, str]:
    """Controller name per role (``open_loop``, ``zero``, ``one``, ``damped``,
    ``undamped``), from the runs' ``kind`` and ``lookahead``; absent roles are left out.

    Parameters
    ----------
    runs : DataFrame
        Run rows with ``controller``, ``kind``, ``lookahead``.
    order : sequence of str
        Display order (the first controller of a role wins).

    >>> import pandas as pd
    >>> runs = pd.DataFrame({"controller": ["d", "ol", "z"], "kind": ["grc_damped", "open_loop", "grc"],
    ...                      "lookahead": [0, None, 0]})
    >>> roles(runs, ["ol", "z", "d"])
    {'open_loop': 'ol', 'zero': 'z', 'damped': 'd', 'undamped': 'z'}
    """
    first = runs.drop_duplicates("controller").set_index("controller")
    found: dict[str, str] = {}
    kinds = [(c, first.at[c, "kind"], _int_or_none(first.at[c, "lookahead"])) for c in order if c in first.index]
    for name, kind, la in kinds:
        role = {("open_loop", None): "open_loop", ("grc", 0): "zero", ("grc", 1): "one"}.get((kind, la))
        if kind == "open_loop":
            role = "open_loop"
        if role and role not in found:
            found[role] = name
        if kind == "grc_damped" and "damped" not in found:
            found["damped"] = name
    if "damped" in found:
        la = next(l for n, k, l in kinds if n == found["damped"])
        plain = next((n for n, k, l in kinds if k == "grc" and l == la), None)
        if plain is not None:
            found["undamped"] = plain
    return found


def interval_table(metrics: "pd.DataFrame", order: Sequence[str], passages: Sequence[str],
                   open_loop: str | None, settings: Bootstrap = BOOTSTRAP) -> "pd.DataFrame":
    """Long table of intervals: per controller, mean total cost, its paired ratio to
    open loop, and the same per passage.

    Parameters
    ----------
    metrics : DataFrame
        ``run_metrics`` output.
    order : sequence of str
        Controllers, in display order.
    passages : sequence of str
        Passage names.
    open_loop : str or None
        The open-loop controller (no ratio rows without one).
    settings : Bootstrap

    Returns
    -------
    DataFrame
        Columns ``controller, quantity, unit, estimate, low, high, n``.
    """
    import pandas as pd

    rows = []
    for name in order:
        mine = metrics[metrics["controller"] == name]
        for label, column in [("total cost", "total_cost")] + [(f"{p} cost", f"cost_mm2[{p}]") for p in passages]:
            if column not in mine:
                continue
            iv = mean_interval(mine[column], settings)
            rows.append((name, f"mean {label}", "mm²", iv))
            if open_loop is not None:
                rows.append((name, f"{label} / open loop (paired)", "ratio",
                             ratio_interval(metrics, column, name, open_loop, settings)))
    return pd.DataFrame([{"controller": c, "quantity": q, "unit": u, "estimate": iv.estimate, "low": iv.low,
                          "high": iv.high, "n": iv.n} for c, q, u, iv in rows],
                        columns=["controller", "quantity", "unit", "estimate", "low", "high", "n"])


def third_passage(passages: Sequence[str]) -> str | None:
    """``passage 3`` if the plan names one, else the third passage, else None.

    Parameters
    ----------
    passages : sequence of str

    >>> third_passage(["a", "b", "c"]), third_passage(["passage 3", "x"]), third_passage(["a"])
    ('c', 'passage 3', None)
    """
    if "passage 3" in passages:
        return "passage 3"
    return passages[2] if len(passages) >= 3 else None


def _margin_interval(metrics: "pd.DataFrame", zero: str, one: str, passages: Sequence[str], target: str,
                     settings: Bootstrap) -> Interval:
    """Claim 2b: ``red[target] - max_{p != target} red[p]``, ``red = zero - one`` (paired)."""
    cols = [f"cost_mm2[{p}]" for p in passages]
    if any(c not in metrics for c in cols):
        return Interval(np.nan, np.nan, np.nan, 0)
    wide = {c: metrics[metrics["controller"] == c].set_index("run")[cols] for c in (zero, one)}
    red = (wide[zero] - wide[one]).dropna()
    k = list(passages).index(target)
    columns = [red[c].to_numpy(float) for c in cols]

    def margin(*r: np.ndarray) -> np.ndarray:
        means = np.stack([x.mean(axis=1) for x in r])
        others = np.delete(means, k, axis=0)
        return means[k] - others.max(axis=0)

    return bootstrap(columns, margin, settings)


@dataclass(frozen=True)
class Part:
    """One part of a claim: ``claim`` number, ``label`` (1a ...), ``statement``,
    ``interval``, claimed ``side`` of ``null``, ``unit``, ``note`` (why not measured)."""

    claim: int
    label: str
    statement: str
    interval: Interval
    side: str
    null: float
    unit: str
    note: str = ""

    @property
    def verdict(self) -> str:
        return self.interval.verdict(self.side, self.null)


CLAIMS = {
    1: "Both GRC modes cut cost vs open loop",
    2: "One-step cuts more than zero-step, most in passage 3",
    3: "One-step oscillates less than zero-step, commanded and executed",
    4: "Damping cuts oscillation at some cost",
}
_NONE = Interval(np.nan, np.nan, np.nan, 0)


def claim_parts(metrics: "pd.DataFrame", found: Mapping[str, str], passages: Sequence[str],
                settings: Bootstrap = BOOTSTRAP) -> list[Part]:
    """The parts of the four claims, measured (definitions: module docstring).

    Parameters
    ----------
    metrics : DataFrame
        ``run_metrics`` output.
    found : mapping
        ``roles`` output.
    passages : sequence of str
        Passage names in plan order.
    settings : Bootstrap
    """
    ol, zero, one = found.get("open_loop"), found.get("zero"), found.get("one")
    damped, undamped = found.get("damped"), found.get("undamped")

    def part(claim, label, statement, need, make, side, null, unit):
        missing = [r for r, name in need if name is None]
        if missing:
            return Part(claim, label, statement, _NONE, side, null, unit, f"no {missing[0]} controller")
        return Part(claim, label, statement, make(), side, null, unit)

    third = third_passage(list(passages))
    parts = [
        part(1, "1a", "zero-step / open-loop mean total cost < 1", [("zero-step", zero), ("open-loop", ol)],
             lambda: ratio_interval(metrics, "total_cost", zero, ol, settings), "<", 1.0, "ratio"),
        part(1, "1b", "one-step / open-loop mean total cost < 1", [("one-step", one), ("open-loop", ol)],
             lambda: ratio_interval(metrics, "total_cost", one, ol, settings), "<", 1.0, "ratio"),
        part(2, "2a", "one-step / zero-step mean total cost < 1", [("one-step", one), ("zero-step", zero)],
             lambda: ratio_interval(metrics, "total_cost", one, zero, settings), "<", 1.0, "ratio"),
        part(2, "2b", f"reduction zero - one in {third or 'passage 3'} minus the largest elsewhere > 0",
             [("one-step", one), ("zero-step", zero)],
             lambda: (_margin_interval(metrics, zero, one, list(passages), third, settings) if third else _NONE),
             ">", 0.0, "mm²"),
        part(3, "3a", "one - zero commanded path oscillation < 0", [("one-step", one), ("zero-step", zero)],
             lambda: difference_interval(metrics, "commanded_oscillation_mm[path]", one, zero, settings),
             "<", 0.0, "mm"),
        part(3, "3b", "one - zero executed path oscillation < 0", [("one-step", one), ("zero-step", zero)],
             lambda: difference_interval(metrics, "oscillation_mm[path]", one, zero, settings), "<", 0.0, "mm"),
        part(4, "4a", "damped - undamped commanded path oscillation < 0",
             [("grc_damped", damped), ("plain grc with the damped one's lookahead", undamped)],
             lambda: difference_interval(metrics, "commanded_oscillation_mm[path]", damped, undamped, settings),
             "<", 0.0, "mm"),
        part(4, "4b", "damped / undamped mean total cost > 1", [("grc_damped", damped), ("plain grc with the damped one's lookahead", undamped)],
             lambda: ratio_interval(metrics, "total_cost", damped, undamped, settings), ">", 1.0, "ratio"),
    ]
    if third is None:
        parts[3] = Part(2, "2b", parts[3].statement, _NONE, ">", 0.0, "mm²", "fewer than 3 passages in the plan")
    return parts


def combine(verdicts: Sequence[str]) -> str:
    """A claim's verdict from its parts' (module docstring).

    Parameters
    ----------
    verdicts : sequence of str

    >>> combine([HOLDS, HOLDS]), combine([HOLDS, INCONCLUSIVE]), combine([INCONCLUSIVE, FAILS])
    ('holds', 'inconclusive', 'does not hold')
    """
    if verdicts and all(v == HOLDS for v in verdicts):
        return HOLDS
    return FAILS if any(v == FAILS for v in verdicts) else INCONCLUSIVE


def claims_table(parts: Sequence[Part]) -> "pd.DataFrame":
    """The claims table: per claim a row with its combined verdict, then its parts.

    Parameters
    ----------
    parts : sequence of Part
        ``claim_parts`` output.

    Returns
    -------
    DataFrame
        Columns ``claim, statement, unit, estimate, low, high, n, verdict, note``.
    """
    import pandas as pd

    rows = []
    for number, text in CLAIMS.items():
        mine = [p for p in parts if p.claim == number]
        rows.append({"claim": str(number), "statement": text, "unit": "", "estimate": np.nan, "low": np.nan,
                     "high": np.nan, "n": np.nan, "verdict": combine([p.verdict for p in mine]), "note": ""})
        for p in mine:
            iv = p.interval
            rows.append({"claim": p.label, "statement": p.statement, "unit": p.unit, "estimate": iv.estimate,
                         "low": iv.low, "high": iv.high, "n": iv.n, "verdict": p.verdict, "note": p.note})
    table = pd.DataFrame(rows)
    table["n"] = pd.array([None if v != v else int(v) for v in table["n"]], dtype="Int64")
    return table
