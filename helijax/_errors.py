"""Errors helijax raises on bad input: one line each, naming the culprit."""

from __future__ import annotations


class SweepError(ValueError):
    """Bad sweep input; the message is one line and names the culprit."""

