"""The paper's published results (Table II), to print beside ours."""

from __future__ import annotations

from typing import NamedTuple


class PaperRow(NamedTuple):
    test: str
    e_At: float  # rad
    e_g: float  # m


# (scenario name, method) -> Table II row. "center" is the fixed-scale baseline of [1], [18].
TABLE_II: dict[tuple[str, str], PaperRow] = {
    ("paper-test1", "hull"): PaperRow("1", 0.0277, 0.0123),
    ("paper-test2", "hull"): PaperRow("2", 0.0301, 0.0218),
    ("paper-test3", "hull"): PaperRow("3", 0.0381, 0.0146),
    ("paper-test4", "center"): PaperRow("4", 0.0392, 0.7127),
    ("paper-test4", "hull"): PaperRow("4", 0.0229, 0.0110),
    ("paper-test5", "center"): PaperRow("5", 0.0493, 0.8165),
    ("paper-test5", "hull"): PaperRow("5", 0.0265, 0.0150),
    ("paper-test6a", "hull"): PaperRow("6A (real)", 0.0487, 0.0016),
    ("paper-test6b", "hull"): PaperRow("6B (real)", 0.0399, 0.0072),
    ("paper-test7", "hull"): PaperRow("7 (real)", 0.0159, 0.0064),
}
