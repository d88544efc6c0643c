"""One fitted parameter's result (:class:`Estimate`), as :func:`.fit.identify` reports it."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Estimate:
    """One parameter's result: its value, 95% interval (NaN where not fitted), standard error,
    whether the log pins it down, and why not."""

    name: str
    key: str
    value: float
    ci_low: float
    ci_high: float
    std_error: float
    identifiable: bool
    reason: str
    start: float
    unit: str
    segments: float = math.nan  # the effective number of segments its interval rests on
