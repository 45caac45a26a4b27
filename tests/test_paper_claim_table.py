"""The README's "Does assisted reward design help?" table is the one generated from the recorded runs."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))

import paper_claim_table  # noqa: E402


def test_the_readme_table_matches_the_result_files():
    current = paper_claim_table.readme_table()
    assert current is not None, "README.md lacks the generated paper-claim table block"
    assert current == paper_claim_table.table(), "stale: run python benchmarks/paper_claim_table.py --write"
