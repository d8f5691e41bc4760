"""The systemd unit as systemd itself reads it (``systemd-analyze verify``)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNIT = ROOT / "config" / "amm.service"


def sections(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    current = ""
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            current = line.strip("[]")
            continue
        out.setdefault(current, []).append(line.split("=", 1)[0])
    return out


def test_start_limits_are_in_the_unit_section():
    keys = sections(UNIT.read_text())
    assert {"StartLimitIntervalSec", "StartLimitBurst"} <= set(keys["Unit"])
    assert not {"StartLimitIntervalSec", "StartLimitBurst"} & set(keys["Service"])


def test_documentation_points_to_a_file_the_install_creates():
    """Every guide that installs the unit installs the page its Documentation= names."""
    doc = re.search(r"^Documentation=file://(\S+)$", UNIT.read_text(), re.M).group(1)
    guides = [p for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
              if "config/amm.service /etc/systemd/system/amm.service" in p.read_text()]
    assert guides, "no guide installs config/amm.service"
    for guide in guides:
        assert f"docs/companion.md {doc}" in guide.read_text(), f"{guide.name} does not install {doc}"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_finds_nothing(tmp_path):
    # The installed ExecStart (/opt/amm/venv/bin/amm) does not exist here: point it at a real binary.
    text = re.sub(r"^ExecStart=\S+", "ExecStart=/bin/true", UNIT.read_text(), flags=re.M)
    unit = tmp_path / "amm.service"
    unit.write_text(text)
    res = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                         timeout=60)
    complaints = [line for line in (res.stdout + res.stderr).splitlines() if "amm.service" in line]
    assert not complaints, complaints
