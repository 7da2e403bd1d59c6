"""Samples of config keys for studies: distributions, Latin hypercube, per-row seeds.

``--sample KEY=DIST`` names a distribution:

- ``uniform(low,high)``; ``normal(mean,sd)``; ``triangular(low,mode,high)``;
- ``lognormal(mu,sigma)``, of the underlying normal (the value is ``exp(N(mu, sigma))``);
- ``choice(v1,v2,...)``, each value equally likely (numbers, or words such as ``dry``).

Every draw is an inverse CDF of a uniform number, so plain sampling and the Latin
hypercube share one code path. Row ``j`` of a study draws its uniforms from its own
generator, seeded from ``(seed, j)`` (numpy's ``SeedSequence`` with the row as spawn key):
a row's values depend on the seed and its index only, never on how the rows are split into
chunks or spread over workers. The Latin hypercube (``--lhs``) splits each key's [0, 1)
into ``n`` strata and puts one row in each, in an order drawn from the study's seed; within
its stratum a row's place is its own uniform.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import ndtri

from cabs_rig.config import parse_yaml, split_key_value
from cabs_rig.errors import UsageError

__all__ = ["Distribution", "Sampler", "parse_distribution", "parse_sample", "wilson_interval"]

_FORM = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*$")
_ARITY = {"uniform": 2, "normal": 2, "triangular": 3, "lognormal": 2}


@dataclass(frozen=True)
class Distribution:
    """One key's distribution: ``kind`` and its arguments (``values`` for ``choice``)."""

    kind: str
    args: tuple[float, ...] = ()
    values: tuple[Any, ...] = ()

    def ppf(self, u: np.ndarray) -> np.ndarray | list[Any]:
        """The values at the uniform numbers ``u`` (inverse CDF)."""
        a = self.args
        if self.kind == "uniform":
            return np.asarray(a[0] + u * (a[1] - a[0]))
        if self.kind == "normal":
            return np.asarray(a[0] + a[1] * ndtri(u))
        if self.kind == "lognormal":
            return np.asarray(np.exp(a[0] + a[1] * ndtri(u)))
        if self.kind == "triangular":
            lo, mode, hi = a
            f = (mode - lo) / (hi - lo)
            left = lo + np.sqrt(u * (hi - lo) * (mode - lo))
            right = hi - np.sqrt((1.0 - u) * (hi - lo) * (hi - mode))
            return np.asarray(np.where(u < f, left, right))
        idx = np.minimum((u * len(self.values)).astype(int), len(self.values) - 1)
        return [self.values[i] for i in idx]

    def mean(self) -> float:
        """The distribution's mean (numeric kinds)."""
        a = self.args
        if self.kind == "uniform":
            return (a[0] + a[1]) / 2
        if self.kind == "normal":
            return a[0]
        if self.kind == "lognormal":
            return math.exp(a[0] + a[1] ** 2 / 2)
        if self.kind == "triangular":
            return sum(a) / 3
        return float(np.mean([float(v) for v in self.values]))

    def __str__(self) -> str:
        if self.kind == "choice":
            return f"choice({','.join(str(v) for v in self.values)})"
        return f"{self.kind}({','.join(f'{x:g}' for x in self.args)})"


def parse_distribution(text: str, where: str = "--sample") -> Distribution:
    """``uniform(0.3,0.35)`` and the others (see the module docstring); raises
    :class:`UsageError` naming what is wrong."""
    m = _FORM.match(text)
    if not m:
        raise UsageError(f"{where}: expected uniform(low,high), normal(mean,sd), triangular(low,mode,high), "
                         f"lognormal(mu,sigma) or choice(v1,v2,...), got {text!r}")
    kind, inner = m.group(1), m.group(2)
    parts = [p.strip() for p in inner.split(",")] if inner.strip() else []
    if kind == "choice":
        if not parts:
            raise UsageError(f"{where}: choice() needs at least one value")
        return Distribution("choice", values=tuple(parse_yaml(p) for p in parts))
    if kind not in _ARITY:
        raise UsageError(f"{where}: unknown distribution {kind!r} (uniform, normal, triangular, lognormal, choice)")
    if len(parts) != _ARITY[kind]:
        raise UsageError(f"{where}: {kind} takes {_ARITY[kind]} numbers, got {len(parts)}")
    try:
        args = tuple(float(parse_yaml(p)) for p in parts)
    except (TypeError, ValueError) as err:
        raise UsageError(f"{where}: {kind}'s arguments must be numbers, got {inner!r}") from err
    if not all(math.isfinite(x) for x in args):
        raise UsageError(f"{where}: {kind}'s arguments must be finite")
    if kind == "uniform" and not args[0] < args[1]:
        raise UsageError(f"{where}: uniform(low,high) needs low < high")
    if kind in ("normal", "lognormal") and not args[1] > 0:
        raise UsageError(f"{where}: {kind}'s spread must be > 0")
    if kind == "triangular" and not (args[0] <= args[1] <= args[2] and args[0] < args[2]):
        raise UsageError(f"{where}: triangular(low,mode,high) needs low <= mode <= high, low < high")
    return Distribution(kind, args)


def parse_sample(text: str) -> tuple[str, Distribution]:
    """``KEY=DIST`` -> ``(key, distribution)``."""
    key, rhs = split_key_value(text, "--sample", "KEY=DIST, e.g. brakes.pad_mu=normal(0.31,0.01)")
    return key, parse_distribution(rhs.strip(), f"--sample {key}")


class Sampler:
    """``n`` rows of the sampled ``keys``: row ``j``'s values from ``(seed, j)`` alone
    (plus the study-wide stratum order when ``lhs``)."""

    def __init__(self, dists: Sequence[tuple[str, Distribution]], n: int, seed: int = 0, lhs: bool = False) -> None:
        if n < 1:
            raise UsageError("--n must be at least 1")
        self.dists = list(dists)
        self.n = int(n)
        self.seed = int(seed)
        self.lhs = bool(lhs)
        k = len(self.dists)
        # the strata's order: one permutation per key, from the study's own stream
        order_rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(2**31 - 1,)))
        self._strata = np.stack([order_rng.permutation(self.n) for _ in range(k)]) if lhs and k else None

    def uniforms(self, j: int) -> np.ndarray:
        """Row ``j``'s uniform numbers, one per key."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(j,)))
        u = rng.random(len(self.dists))
        if self._strata is not None:
            u = (self._strata[:, j] + u) / self.n
        return u

    def row(self, j: int) -> dict[str, Any]:
        """Row ``j``'s values, by key."""
        u = self.uniforms(j)
        out: dict[str, Any] = {}
        for i, (key, d) in enumerate(self.dists):
            v = d.ppf(np.array([u[i]]))[0]
            out[key] = v if d.kind == "choice" else float(v)
        return out

    def rows(self) -> list[dict[str, Any]]:
        return [self.row(j) for j in range(self.n)]


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson's score interval (95 % by default) for ``k`` successes in ``n`` trials."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))
