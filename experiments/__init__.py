"""The paper's Section V-VI as one command: strategy sweeps, result tables, claim checks and figures."""

from __future__ import annotations
