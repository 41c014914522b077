"""The pytest plugin of mcadas (entry point ``pytest11: mcadas``, loaded when mcadas is
installed; disable with ``-p no:mcadas``).

A failed :func:`~mcadas.testing.assert_property` / :func:`~mcadas.testing.assert_value`
carries its whole explanation (property, value, bounds, threshold, witness path) in its
message, so the plugin reports it with a short traceback: the test's own line that made the
assertion and then the message, instead of the whole test function and mcadas's frames.
An explicit ``--tb`` choice is respected.

Only this module imports pytest, and only pytest imports this module.
"""

from __future__ import annotations

import sys

import pytest


def _is_property_failure(exc: BaseException) -> bool:
    mod = sys.modules.get("mcadas.testing")   # not imported: no assertion of ours ran
    return mod is not None and isinstance(exc, mod.PropertyAssertionError)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    excinfo = call.excinfo
    if (report.failed and excinfo is not None and isinstance(item, pytest.Item)
            and _is_property_failure(excinfo.value)
            and item.config.getoption("tbstyle", "auto") == "auto"):
        # Node.repr_failure with an explicit style (Function.repr_failure has no style
        # argument); the item's traceback filter still cuts the frames above the test
        report.longrepr = pytest.Item.repr_failure(item, excinfo, style="short")
    return report
