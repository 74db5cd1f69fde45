"""Generate ``thetad_hil.py`` from ``thetad_hil.xml`` with pymavlink's own generator (mavgen,
MAVLink 2, Python 3). Run from anywhere: ``python telemetry/dialect/generate.py``; the module
is committed, and tests/test_mavlink_dialect.py checks it is what this makes of the XML."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
XML = "thetad_hil.xml"
MODULE = "thetad_hil.py"


def generate(out_dir: Path) -> Path:
    """Write the generated module into ``out_dir``; returns its path."""
    from pymavlink.generator import mavgen

    cwd = os.getcwd()
    os.chdir(HERE)                    # the module names the XML as given: relative, no path
    try:
        opts = mavgen.Opts(str(Path(out_dir) / Path(MODULE).stem), wire_protocol="2.0",
                           language="Python3", validate=True, strict_units=False)
        if not mavgen.mavgen(opts, [XML]):
            raise RuntimeError(f"mavgen failed on {XML}")
    finally:
        os.chdir(cwd)
    return Path(out_dir) / MODULE


def generated_text() -> str:
    """What mavgen makes of the XML now (generated into a scratch directory)."""
    with tempfile.TemporaryDirectory() as tmp:
        return generate(Path(tmp)).read_text()


if __name__ == "__main__":
    (HERE / MODULE).write_text(generated_text())
    print(f"wrote {HERE / MODULE}", file=sys.stderr)
