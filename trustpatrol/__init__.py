"""trustpatrol: trust-based multi-robot patrolling over Eclipse Zenoh.

The public API (see :mod:`trustpatrol.api`)::

    import trustpatrol as tp
    result = tp.run(tp.Scenario.museum(), strategy="central", seed=1)
    print(result.summary["running_max_mean_s"])

The installed distribution holds one top-level package, ``trustpatrol``; the repository's folders
``agents/``, ``authority/``, ``common/``, ``deploy/`` and ``experiments/`` are its sub-packages
(``trustpatrol.agents`` ...), mapped in ``pyproject.toml``. This package is the top layer: the API and
the ``trustpatrol`` command (:mod:`trustpatrol.cli`).
"""

from __future__ import annotations

from typing import Any

from trustpatrol import _native

_native.use_current_sources()

__version__ = "0.1.0"

__all__ = ["ConfigError", "LaunchError", "ResultsSchemaError", "RunResult", "Scenario", "experiment", "run",
           "__version__"]


def __getattr__(name: str) -> Any:
    """The API's names, imported on first use: ``python -m trustpatrol.agents`` must not pay for them."""
    if name in __all__ and name != "__version__":
        from trustpatrol import api

        return getattr(api, name)
    raise AttributeError(f"module 'trustpatrol' has no attribute {name!r}")
