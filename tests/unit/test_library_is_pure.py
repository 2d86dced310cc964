"""The library (``helipad``) stays pure: no transport, wire format or recording package."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import helipad
import schemas

FORBIDDEN = ("zenoh", "msgpack", "mcap")


def test_importing_every_library_module_loads_no_transport_wire_or_recording_package():
    modules = sorted(m.name for m in pkgutil.walk_packages(helipad.__path__, "helipad."))
    assert "helipad.landing" in modules and "helipad.sim.closedloop" in modules
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        f"print(' '.join(m for m in {FORBIDDEN!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"the library loaded {out.stdout.strip()}"


def test_every_name_schemas_exports_resolves_and_a_typo_is_an_attribute_error():
    for name in schemas.__all__:
        assert getattr(schemas, name) is not None, name
    assert sorted(schemas.__all__) == sorted(schemas._MODULE_OF)
    try:
        schemas.Trak  # noqa: B018
    except AttributeError as exc:
        assert "Trak" in str(exc)
    else:
        raise AssertionError("a misspelt name resolved")
