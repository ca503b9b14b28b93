"""What the paper itself reported, quoted as the paper beside the study's own numbers.

Every sentence of the report about the paper's own design or results goes through `paper_says`, so it
is printed as a marked quotation ("Paper: ...") and never passes for a statement about this study;
tests/test_report_wording.py skips the arguments of `paper_says` and nothing else when it looks for
the paper's design baked into the report.
"""

from __future__ import annotations

from dataclasses import dataclass

SOURCE = "Roberts & Koditschek 2021"


@dataclass(frozen=True)
class Quote:
    """A statement of the paper, with where in the paper it is."""

    text: str
    where: str

    def __str__(self) -> str:
        return f"{SOURCE}, {self.where}: {self.text}"


def paper_says(text: str, where: str) -> Quote:
    """Mark `text` as the paper's (section, table or figure `where`)."""
    return Quote(text, where)


QUOTES = {
    "table1": paper_says("no AD coefficient effect in any foot and stiffness combination, p = 0.29 to 0.47",
                         "Table 1"),
    "table2": paper_says("pooled AD against CE p = 0.002 to 0.071", "Table 2"),
    "table4": paper_says("savings 14, 15, 10 and 11 % (small foot soft and stiff, large foot soft and stiff)",
                         "Table 4"),
    "table5": paper_says("CE cost did not depend on foot size (p > 0.5 for both stiffnesses)", "Section 3.3"),
    "pooled": paper_says("pooled across AD coefficients and feet, AD against CE was significant at both "
                         "stiffnesses", "Section 3.1"),
    "heights": paper_says("AD jumped as high as CE or up to 3 mm higher: 'no loss to jump height'", "Section 3.4"),
    "foot": paper_says("the percent savings was much more affected by the foot size than the extension stiffness",
                       "Section 3.2"),
    "starts": paper_says("no detectable difference in power consumption between trials with several starts "
                         "and one start", "Section 2.4.3"),
    "jump_counts": paper_says("185 to 272 accepted jumps per condition", "Section 2.4.5"),
    "voltage": paper_says("recharged to the storage voltage of 15.4 V; the voltage that turns charge into energy "
                          "is not stated", "Sections 2.4.3-2.4.4"),
}
