"""The parameter tables of the READMEs name exactly the fields of their Structs (no default is copied:
`biped params` prints those)."""

import re
from pathlib import Path

import pytest

from services.analytic.capture_step import CaptureStepParams
from services.estimation.estimator import EstimatorParams

ROOT = Path(__file__).resolve().parents[1]


def documented_fields(readme: Path, section: str) -> set[str]:
    """The backticked names in the first column of the table under the heading ``section``."""
    text = readme.read_text().split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    names: set[str] = set()
    for line in text.splitlines():
        if line.startswith("| `"):
            names.update(re.findall(r"`([A-Za-z_]\w*)`", line.split("|")[1]))
    return names


@pytest.mark.parametrize("readme, section, struct", [
    ("services/analytic/README.md", "Parameters", CaptureStepParams),
    ("services/estimation/README.md", "Parameters (`EstimatorParams`)", EstimatorParams),
])
def test_readme_parameter_table_lists_every_field(readme, section, struct):
    assert documented_fields(ROOT / readme, section) == set(struct.__struct_fields__)
