"""The LICENSE file is the full text of the license package.xml and setup.py declare."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_license_file_matches_package_xml():
    declared = re.search(r"<license>(.*?)</license>", (ROOT / "package.xml").read_text())
    assert declared and declared.group(1) == "Apache-2.0"
    assert "license='Apache-2.0'" in (ROOT / "setup.py").read_text()
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION" in text
    assert "END OF TERMS AND CONDITIONS" in text
