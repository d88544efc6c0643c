"""Identification of a robot's asymmetries from its log: read and check the log (:mod:`.log`),
shoot the plant over it for a population of parameter rows (:mod:`.model`), what can be
fitted (:mod:`.settings`), the least-squares problem and its Jacobian (:mod:`.problem`), the
fit with confidence intervals and an identifiability report (:mod:`.fit`), and the
excitation manoeuvre that records a log pinning every parameter (:mod:`.excitation`)."""

from .fit import (
    DEFAULT_FIT,
    PARAMETERS,
    Estimate,
    Identification,
    IdentifySettings,
    identify,
    start_values,
)
from .log import CHANNELS, Log, LogError, read_log

__all__ = [
    "CHANNELS",
    "DEFAULT_FIT",
    "PARAMETERS",
    "Estimate",
    "Identification",
    "IdentifySettings",
    "Log",
    "LogError",
    "identify",
    "read_log",
    "start_values",
]
