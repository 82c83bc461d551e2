"""Errors helijax raises on bad input or a failed run: one line each, naming the culprit.

Every one derives from :class:`HelijaxError`, so ``except hj.HelijaxError``
catches what helijax itself reports (and lets genuine bugs through). Each
also keeps the built-in base it had (``ValueError``, ``OSError``), so code
that caught those still does.
"""

from __future__ import annotations


class HelijaxError(Exception):
    """Base class of the errors helijax raises; the message is one line and names the culprit."""


class SweepError(HelijaxError, ValueError):
    """Bad sweep input; the message is one line and names the culprit."""


class ClusterError(HelijaxError, OSError):
    """The cluster failed the sweep (scheduler lost, worker mismatch, task error); the message is one line."""


class FieldError(HelijaxError, ValueError):
    """A vector field JAX cannot trace (e.g. a Python ``if`` on the state); the message says what to write instead."""


class EvidenceError(HelijaxError, ValueError):
    """Bad regime-evidence settings (observable, budget, ...); the message is one line and names the culprit."""
