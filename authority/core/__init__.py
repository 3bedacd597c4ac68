"""The trust authority's pure core: ledger, central monitor (paper Fig. 2), owner table and records."""

from __future__ import annotations

from trustpatrol.authority.core.authority_core import AUTHORITY_ID, AuthorityCore, AuthorityError
from trustpatrol.authority.core.records import RunRecords

__all__ = ["AUTHORITY_ID", "AuthorityCore", "AuthorityError", "RunRecords"]
