"""trustpatrol: trust-based multi-robot patrolling over Eclipse Zenoh.

The installed distribution holds one top-level package, ``trustpatrol``; the repository's folders
``agents/``, ``authority/``, ``common/``, ``deploy/`` and ``experiments/`` are its sub-packages
(``trustpatrol.agents`` ...), mapped in ``pyproject.toml``. This package itself is the top layer: the
``trustpatrol`` command (:mod:`trustpatrol.cli`).
"""

from __future__ import annotations

__version__ = "0.1.0"
