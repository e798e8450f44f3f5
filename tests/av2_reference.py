"""The ``av2`` package (argoverse/av2-api) as the reference of the AV2 conformance tests.

It is an optional test dependency (``pip install -e '.[av2-conformance]'`` and
``pip install --no-deps av2==0.3.6``, which ``make setup`` runs); where it is absent the tests
that need it are skipped with this message. ftgn itself never imports it.
"""

from __future__ import annotations

from types import ModuleType

import pytest

MISSING = (
    "the av2 package is not installed: pip install -e '.[av2-conformance]' && "
    "pip install --no-deps av2==0.3.6 (make setup does both)"
)


def av2_module(name: str) -> ModuleType:
    """``av2.<name>``, or skip the test with :data:`MISSING`."""
    module: ModuleType = pytest.importorskip(f"av2.{name}", reason=MISSING)
    return module
